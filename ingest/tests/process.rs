//! Ingest processing on the shared fixtures: the chest-relative hand pose against the truth
//! (≤ 5 mm and ≤ 0.5° RMS), anchoring residuals reported, both sessions accepted.

use std::path::{Path, PathBuf};

use mumi_catalog::Metric;
use mumi_ingest::{IngestConfig, Processed, process};
use mumi_session::{TopicNames, read_recording};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

/// `t_ns → rel pose, gripper` from a truth CSV.
fn truth_rel(csv: &Path) -> Vec<(i64, Isometry3<f64>, f64)> {
    std::fs::read_to_string(csv)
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
        .collect()
}

/// RMS position (mm) and rotation (deg) error of `rel`, and mean gripper error.
pub fn rel_errors(p: &Processed, truth: &[(i64, Isometry3<f64>, f64)]) -> (f64, f64, f64) {
    let (mut se_t, mut se_r, mut e_g, mut n) = (0.0, 0.0, 0.0, 0.0);
    for f in &p.frames {
        let i = truth
            .iter()
            .position(|r| r.0 >= f.t_ns)
            .unwrap_or(truth.len() - 1);
        let (t, rel, g) = truth[i];
        assert!(
            (t - f.t_ns).abs() < 5_000_000,
            "no truth row near {}",
            f.t_ns
        );
        se_t += (f.rel.translation.vector - rel.translation.vector).norm_squared();
        se_r += f.rel.rotation.angle_to(&rel.rotation).powi(2);
        e_g += (f.gripper - g).abs();
        n += 1.0;
    }
    (
        (se_t / n).sqrt() * 1e3,
        (se_r / n).sqrt().to_degrees(),
        e_g / n,
    )
}

fn run(name: &str, truth: &str) -> Processed {
    let rec = read_recording(&fixtures().join(name), &TopicNames::default()).unwrap();
    let cfg = IngestConfig::default();
    let p = process(rec, &cfg);
    let (mm, deg, grip) = rel_errors(&p, &truth_rel(&fixtures().join(truth)));
    eprintln!(
        "{name}: {} frames, rel error {mm:.2} mm / {deg:.3}° RMS, gripper {grip:.3}; anchors chest {:.2} mm / {:.3}° ({} det), hand {:.2} mm / {:.3}° ({} det); reasons {:?}",
        p.frames.len(),
        p.quality.node(Metric::AnchorRmsMm, 0),
        p.quality.node(Metric::AnchorRmsDeg, 0),
        p.quality.node(Metric::BoardDetections, 0),
        p.quality.node(Metric::AnchorRmsMm, 1),
        p.quality.node(Metric::AnchorRmsDeg, 1),
        p.quality.node(Metric::BoardDetections, 1),
        p.reject_reasons
    );
    assert!(mm <= 5.0, "{name}: rel position error {mm} mm RMS");
    assert!(deg <= 0.5, "{name}: rel rotation error {deg}° RMS");
    assert!(grip < 0.05, "{name}: gripper error {grip}");
    p
}

#[test]
fn session_a_decouples_within_bounds() {
    let p = run("session-a.mcap", "session-a.truth.csv");
    assert!(p.frames.len() >= 29, "{} frames", p.frames.len());
    assert!((0..2).all(|n| p.quality.node(Metric::AnchorRmsMm, n).is_finite()));
    assert!(p.accepted(), "{:?}", p.reject_reasons);
    assert_eq!(p.task, "tea_bag_placement");
}

#[test]
fn session_b_decouples_within_bounds() {
    let p = run("session-b", "session-b.truth.csv");
    assert!(p.frames.len() >= 39);
    assert!(p.accepted(), "{:?}", p.reject_reasons);
    // 10 Hz grid on absolute 100 ms boundaries; images at most half a frame away.
    assert!(p.frames.iter().all(|f| f.t_ns % 100_000_000 == 0));
    assert!(p.quality.get(Metric::SyncMax) <= 16.7 + 7.0);
    // The fixtures' operator turns with the chest camera ahead of the turning axis.
    let lateral = p.quality.get(Metric::LateralSpeed);
    assert!(lateral > 0.0 && lateral < 0.15, "lateral q99 {lateral} m/s");
}

/// Damage made in memory on a good recording: each gets its named reason.
#[test]
fn backwards_stamps_nan_poses_and_empty_images_are_named() {
    let read =
        || read_recording(&fixtures().join("session-a.mcap"), &TopicNames::default()).unwrap();
    let cfg = IngestConfig::default();

    let mut rec = read();
    rec.chest.imu.swap(100, 101);
    let p = process(rec, &cfg);
    assert!(
        p.reject_reasons
            .iter()
            .any(|r| r.starts_with("stamps_backwards_chest=")),
        "{:?}",
        p.reject_reasons
    );

    // A zeroed clock: every stamp of the hand's streams 0.
    let mut rec = read();
    rec.hand.images.iter_mut().for_each(|i| i.stamp_ns = 0);
    rec.hand.imu.iter_mut().for_each(|i| i.stamp_ns = 0);
    rec.hand.odometry.iter_mut().for_each(|o| o.stamp_ns = 0);
    let p = process(rec, &cfg);
    assert!(
        p.reject_reasons
            .iter()
            .any(|r| r == "stamps_repeated_pct_hand=100.000>5"),
        "{:?}",
        p.reject_reasons
    );

    let mut rec = read();
    rec.hand.odometry[10].world_from_imu.translation.vector.x = f64::NAN;
    let p = process(rec, &cfg);
    assert!(
        p.reject_reasons.iter().any(|r| r == "nan_poses_hand=1>0"),
        "{:?}",
        p.reject_reasons
    );
    // The NaN sample is dropped; the rest still decouples.
    assert!(p.frames.len() >= 29);

    let mut rec = read();
    for img in rec.chest.images.iter_mut().step_by(3) {
        img.data.clear();
    }
    let p = process(rec, &cfg);
    assert!(
        p.reject_reasons
            .iter()
            .any(|r| r.starts_with("bad_images_chest=")),
        "{:?}",
        p.reject_reasons
    );

    let mut rec = read();
    rec.hand.odometry.clear();
    rec.problems.push(mumi_session::Error::MissingTopic {
        topic: "/hand/ov_msckf/odomimu".into(),
        path: "session-a.mcap".into(),
    });
    let p = process(rec, &cfg);
    assert!(
        p.reject_reasons
            .iter()
            .any(|r| r == "missing_topic:/hand/ov_msckf/odomimu"),
        "{:?}",
        p.reject_reasons
    );
    assert!(p.frames.is_empty());
}

/// A session read with its images left in the file (as `mumi ingest` reads) processes to the
/// same frames, quality and verdict as one read whole, and lands in the catalog with the same
/// JPEGs, read back a row group at a time while the frames are written.
#[test]
fn images_left_in_the_file_ingest_the_same_as_images_in_memory() {
    use mumi_session::{ImageBytes, read_recording_with};
    let path = fixtures().join("session-a.mcap");
    let cfg = IngestConfig::default();
    let topics = TopicNames::default();
    let whole = process(read_recording(&path, &topics).unwrap(), &cfg);
    let mut lazy = process(
        read_recording_with(&path, &topics, ImageBytes::InFile).unwrap(),
        &cfg,
    );
    assert!(whole.accepted(), "{:?}", whole.reject_reasons);
    assert_eq!(lazy.reject_reasons, whole.reject_reasons);
    assert_eq!(lazy.quality, whole.quality);
    assert_eq!(lazy.frames.len(), whole.frames.len());
    assert!(lazy.images.is_some() && whole.images.is_none());
    for (l, w) in lazy.frames.iter().zip(&whole.frames) {
        assert_eq!((l.t_ns, l.rel, l.gripper), (w.t_ns, w.rel, w.gripper));
        assert!(l.chest_image.data.is_empty() && l.chest_image.at.is_some());
        assert_eq!(l.hand_image.stamp_ns, w.hand_image.stamp_ns);
    }
    let all: Vec<usize> = (0..lazy.frames.len()).collect();
    let jpegs = lazy.jpegs(&all).unwrap();
    for (j, w) in jpegs.iter().zip(&whole.frames) {
        assert_eq!(j, &[w.chest_image.data.clone(), w.hand_image.data.clone()]);
    }

    let dir = tempfile::tempdir().unwrap();
    let catalog = mumi_catalog::Catalog::open(dir.path()).unwrap();
    let batch = mumi_ingest::to_batch(&mut lazy, "test", &cfg);
    assert!(batch.images.is_some());
    assert!(batch.frames.iter().all(|f| f.chest_jpeg.is_empty()));
    catalog.append(&[batch]).unwrap();
    let stored = catalog
        .frame_records(&mumi_catalog::At::Latest, &lazy.session_id, true)
        .unwrap();
    assert_eq!(stored.len(), whole.frames.len());
    for (s, w) in stored.iter().zip(&whole.frames) {
        assert_eq!(
            (&s.chest_jpeg, &s.hand_jpeg),
            (&w.chest_image.data, &w.hand_image.data)
        );
    }
}
