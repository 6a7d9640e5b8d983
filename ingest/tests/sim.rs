//! Simulated sessions of all four tasks through ingest's processing: the chest-relative hand
//! pose against the simulator's truth (≤ 5 mm, ≤ 0.5° RMS), accepted; every fault rejected
//! with the reason that names it.

use indicatif::ProgressBar;
use mumi_ingest::{IngestConfig, Processed, process};
use mumi_session::{TopicNames, read_recording};
use mumi_sim::{Fault, RigConfig, Task, plan, simulate_session};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn run(
    task: Task,
    fault: Option<Fault>,
    seconds: Option<f64>,
) -> (Processed, Vec<(i64, Isometry3<f64>, f64)>) {
    let dir = tempfile::tempdir().unwrap();
    let spec = plan(1, 3, Some(task), seconds, fault).remove(0);
    let out = simulate_session(
        &spec,
        &RigConfig::default(),
        dir.path(),
        &ProgressBar::hidden(),
    )
    .unwrap();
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
        let m = &p.metrics;
        eprintln!(
            "{task}: {} frames, rel {mm:.2} mm / {deg:.3}°, gripper {grip:.3}; board det {}/{}, anchor {:.1}/{:.1} mm, reach {:.3} m, lateral q99 {:.3} m/s, disp {:.2} m, sync {:.1} ms, vio sigma {:.1}/{:.1} mm",
            p.frames.len(),
            m.chest.board_detections,
            m.hand.board_detections,
            m.chest.anchor_rms_mm,
            m.hand.anchor_rms_mm,
            m.hand_reach_max_m,
            m.lateral_v_q99_mps,
            m.displacement_m,
            m.sync_max_ms,
            m.chest.vio_sigma_max_mm,
            m.hand.vio_sigma_max_mm
        );
        assert!(mm <= 5.0 && deg <= 0.5, "{task}: {mm} mm, {deg}°");
        assert!(grip < 0.05, "{task}: gripper error {grip}");
        assert!(p.accepted(), "{task}: {:?}", p.reject_reasons);
        assert!(
            m.lateral_v_q99_mps < 0.03,
            "{task}: the sim operator keeps lateral speed under 3 cm/s"
        );
    }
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
