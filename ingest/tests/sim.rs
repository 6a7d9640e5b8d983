//! Simulated sessions of all four tasks through ingest's processing: the chest-relative hand
//! pose against the simulator's truth (≤ 5 mm, ≤ 0.5° RMS), accepted; every fault rejected
//! with the reason that names it.

use indicatif::ProgressBar;
use mumi_catalog::Metric;
use mumi_ingest::{IngestConfig, Processed, process};
use mumi_session::{TopicNames, read_recording};
use mumi_sim::{Fault, RigConfig, Task, plan, simulate_session};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn run(
    task: Task,
    fault: Option<Fault>,
    seconds: Option<f64>,
) -> (Processed, Vec<(i64, Isometry3<f64>, f64)>) {
    run_on(&RigConfig::default(), task, fault, seconds)
}

fn run_on(
    rig: &RigConfig,
    task: Task,
    fault: Option<Fault>,
    seconds: Option<f64>,
) -> (Processed, Vec<(i64, Isometry3<f64>, f64)>) {
    let dir = tempfile::tempdir().unwrap();
    let spec = plan(1, 3, Some(task), seconds, fault).remove(0);
    let out = simulate_session(&spec, rig, dir.path(), &ProgressBar::hidden()).unwrap();
    let rec = read_recording(&out.mcap, &TopicNames::default()).unwrap();
    let truth = std::fs::read_to_string(&out.truth_csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
            let rel = Isometry3::from_parts(
                Translation3::new(v[14], v[15], v[16]),
                UnitQuaternion::from_quaternion(Quaternion::new(v[17], v[18], v[19], v[20])),
            );
            (l.split(',').next().unwrap().parse().unwrap(), rel, v[24])
        })
        .collect();
    (process(rec, &IngestConfig::default()), truth)
}

fn errors(p: &Processed, truth: &[(i64, Isometry3<f64>, f64)]) -> (f64, f64, f64) {
    let (mut st, mut sr, mut g, mut n) = (0.0, 0.0, 0.0, 0.0);
    for f in &p.frames {
        let i = truth.partition_point(|r| r.0 < f.t_ns).min(truth.len() - 1);
        assert_eq!(truth[i].0, f.t_ns, "grid stamps fall on truth rows");
        st += (f.rel.translation.vector - truth[i].1.translation.vector).norm_squared();
        sr += f.rel.rotation.angle_to(&truth[i].1.rotation).powi(2);
        g += (f.gripper - truth[i].2).abs();
        n += 1.0;
    }
    ((st / n).sqrt() * 1e3, (sr / n).sqrt().to_degrees(), g / n)
}

#[test]
fn all_four_tasks_decouple_within_bounds_and_pass() {
    for task in Task::ALL {
        let (p, truth) = run(task, None, None);
        let (mm, deg, grip) = errors(&p, &truth);
        let q = &p.quality;
        let metrics: Vec<String> = q
            .columns()
            .iter()
            .map(|(c, _, _, v)| format!("{c} {v:.3}"))
            .collect();
        eprintln!(
            "{task}: {} frames, rel {mm:.2} mm / {deg:.3}°, gripper {grip:.3}; {}",
            p.frames.len(),
            metrics.join(", ")
        );
        assert!(mm <= 5.0 && deg <= 0.5, "{task}: {mm} mm, {deg}°");
        assert!(grip < 0.05, "{task}: gripper error {grip}");
        assert!(p.accepted(), "{task}: {:?}", p.reject_reasons);
        assert!(
            q.get(Metric::LateralSpeed) < 0.03,
            "{task}: the sim operator keeps lateral speed under 3 cm/s"
        );
    }
}

/// A session recorded with a wide hand camera (120°, UMI's wrist camera is wider still) at
/// the rig's 640 × 400 is anchored and decoupled as well, and its catalog row keeps both
/// cameras' focal lengths. (At 320 × 200 the same lens shows the board to the hand camera
/// at half the pixels and the anchor is 2.5× worse: BENCHMARKS.md.)
#[test]
fn a_wide_hand_camera_decouples_and_lands_with_its_focal_length() {
    let rig = RigConfig {
        hand_fx_at_640: RigConfig::fx_at_640_for_fov_deg(120.0),
        ..RigConfig::default()
    };
    let (mut p, truth) = run_on(&rig, Task::TeaBagPlacement, None, None);
    let (mm, deg, grip) = errors(&p, &truth);
    eprintln!("rel {mm:.2} mm / {deg:.3}°, gripper {grip:.3}");
    assert!(mm <= 5.0 && deg <= 0.5, "{mm} mm, {deg}°");
    assert!(grip < 0.05, "gripper error {grip}");
    assert!(p.accepted(), "{:?}", p.reject_reasons);
    let batch = mumi_ingest::to_batch(&mut p, "test", &IngestConfig::default());
    let [chest, hand] = batch
        .session
        .focal_length_px
        .expect("both cameras' CameraInfo");
    assert!((chest - 380.0).abs() < 1e-9, "{chest}");
    assert!(
        (hand - 320.0 / 60f64.to_radians().tan()).abs() < 1e-9,
        "{hand}"
    );
}

#[test]
fn each_fault_is_rejected_with_its_reason() {
    for (fault, needle) in [
        (Fault::VioDiverged, "vio_sigma_max_mm_hand="),
        (Fault::NoBoard, "board_detections_chest=0<"),
        (Fault::Truncated, "truncated"),
        (Fault::TimeJump, "stamp_jump_ms_hand="),
        (Fault::DroppedFrames, "dropped_frames_pct_"),
    ] {
        let (p, _) = run(Task::TeaBagPlacement, Some(fault), Some(12.0));
        eprintln!("{}: {:?}", fault.name(), p.reject_reasons);
        assert!(!p.accepted(), "{} accepted", fault.name());
        assert!(
            p.reject_reasons.iter().any(|r| r.starts_with(needle)),
            "{}: {:?}",
            fault.name(),
            p.reject_reasons
        );
    }
}
