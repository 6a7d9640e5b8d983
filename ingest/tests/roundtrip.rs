//! `mumi simulate`'s sessions decode with the project's reader and match their truth; the
//! board is detected in most chest frames; every fault produces what it names.

use std::path::Path;

use approx::assert_relative_eq;
use indicatif::ProgressBar;
use mumi_ingest::{DetectConfig, Detector};
use mumi_session::{Node, Recording, TopicNames, read_recording};
use mumi_sim::{Fault, RigConfig, SessionOutput, Task, plan, simulate_session};
use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion};

struct Truth {
    t_ns: Vec<i64>,
    chest: Vec<Isometry3<f64>>,
    hand: Vec<Isometry3<f64>>,
    finger_m: Vec<f64>,
    json: serde_json::Value,
}

fn pose(v: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])),
    )
}

fn truth(out: &SessionOutput) -> Truth {
    let text = std::fs::read_to_string(&out.truth_csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), mumi_sim::TRUTH_COLUMNS);
    let mut t = Truth {
        t_ns: vec![],
        chest: vec![],
        hand: vec![],
        finger_m: vec![],
        json: serde_json::Value::Null,
    };
    for line in lines {
        let v: Vec<f64> = line
            .split(',')
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        t.t_ns
            .push(line.split(',').next().unwrap().parse().unwrap());
        t.chest.push(pose(&v[0..7]));
        t.hand.push(pose(&v[7..14]));
        t.finger_m.push(v[25]);
    }
    t.json = serde_json::from_str(&std::fs::read_to_string(&out.truth_json).unwrap()).unwrap();
    t
}

fn matrix(json: &serde_json::Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| json[r][c].as_f64().unwrap())
}

fn iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(
        Translation3::from(m.fixed_view::<3, 1>(0, 3).into_owned()),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

impl Truth {
    fn nearest(&self, t_ns: i64) -> usize {
        let i = self.t_ns.partition_point(|&t| t < t_ns);
        if i == 0 {
            0
        } else if i >= self.t_ns.len() {
            self.t_ns.len() - 1
        } else if t_ns - self.t_ns[i - 1] < self.t_ns[i] - t_ns {
            i - 1
        } else {
            i
        }
    }
}

fn simulate(dir: &Path, task: Task, fault: Option<Fault>, seconds: Option<f64>) -> SessionOutput {
    let spec = plan(1, 7, Some(task), seconds, fault).remove(0);
    simulate_session(&spec, &RigConfig::default(), dir, &ProgressBar::hidden()).unwrap()
}

fn read(out: &SessionOutput) -> Recording {
    read_recording(&out.mcap, &TopicNames::default()).unwrap()
}

#[test]
fn default_session_round_trips_with_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(dir.path(), Task::TeaBagPlacement, None, None);
    let rec = read(&out);
    let truth = truth(&out);
    assert!(rec.problems.is_empty(), "{:?}", rec.problems);
    assert!(rec.damage.is_empty());
    let seconds = out.seconds;
    for node in Node::ALL {
        let n = rec.node(node);
        assert!(
            (n.images.len() as f64 - seconds * 30.0).abs() <= 2.0,
            "{node}: {} images",
            n.images.len()
        );
        assert!(
            (n.imu.len() as f64 - seconds * 200.0).abs() <= 2.0,
            "{node}: {} imu",
            n.imu.len()
        );
        assert_eq!(n.odometry.len(), n.images.len());
        assert_eq!(
            n.world_frame.as_deref(),
            Some(format!("{node}_vio_world").as_str())
        );
        // The extrinsic on /tf_static is the truth's.
        let key = format!("{node}_imu_from_cam");
        assert_relative_eq!(
            n.imu_from_camera.unwrap().to_homogeneous(),
            matrix(&truth.json[&key]),
            epsilon = 1e-9
        );
    }
    assert_eq!(
        rec.hand.images[0].stamp_ns - rec.chest.images[0].stamp_ns,
        7_000_000
    );
    let meta = rec.meta.as_ref().unwrap();
    assert_eq!(meta.task, "tea_bag_placement");
    assert_eq!(meta.finger_marker_ids, [40, 41]);

    // VIO: each node's IMU pose in its own world, the truth's through W_i ← G, within noise.
    for (node, key) in [
        (Node::Chest, "chest_vio_from_g"),
        (Node::Hand, "hand_vio_from_g"),
    ] {
        let vio_from_g = iso(&matrix(&truth.json[key]));
        let imu_from_cam = rec.node(node).imu_from_camera.unwrap();
        let mut worst: f64 = 0.0;
        for o in &rec.node(node).odometry {
            let i = truth.nearest(o.stamp_ns);
            let g_from_cam = if node == Node::Chest {
                truth.chest[i]
            } else {
                truth.hand[i]
            };
            let dt_s = (o.stamp_ns - truth.t_ns[i]) as f64 * 1e-9;
            let expect = vio_from_g * g_from_cam * imu_from_cam.inverse();
            // Truth is 100 Hz; allow for motion over the stamp difference.
            let err = (o.world_from_imu.translation.vector - expect.translation.vector).norm()
                - dt_s.abs() * 1.5;
            worst = worst.max(err);
        }
        assert!(worst < 0.02, "{node}: VIO {worst} m from truth");
    }

    // The board in ≥ 80 % of chest frames, its pose the truth's; fingertips match the truth.
    let det = Detector::new(meta, &DetectConfig::default()).unwrap();
    let g_from_board = iso(&matrix(&truth.json["g_from_board"]));
    let k = rec.chest.intrinsics.clone().unwrap();
    let (mut seen, mut errs) = (0, Vec::new());
    for img in rec.chest.images.iter().step_by(3) {
        if let Some(b) = det.detect_jpeg(&img.data, &k, false).unwrap().board {
            seen += 1;
            let expect = truth.chest[truth.nearest(img.stamp_ns)].inverse() * g_from_board;
            errs.push((b.camera_from_board.translation.vector - expect.translation.vector).norm());
        }
    }
    let total = rec.chest.images.iter().step_by(3).count();
    assert!(
        seen * 10 >= total * 8,
        "board seen in {seen} of {total} chest frames"
    );
    errs.sort_by(f64::total_cmp);
    assert!(
        errs[errs.len() / 2] < 0.02,
        "median board error {} m",
        errs[errs.len() / 2]
    );

    let kh = rec.hand.intrinsics.clone().unwrap();
    let (mut hand_board, mut finger_errs) = (0, Vec::new());
    for img in rec.hand.images.iter().step_by(3) {
        let d = det.detect_jpeg(&img.data, &kh, true).unwrap();
        hand_board += usize::from(d.board.is_some());
        if let Some(f) = d.fingers {
            finger_errs.push((f.distance_m - truth.finger_m[truth.nearest(img.stamp_ns)]).abs());
        }
    }
    let hand_total = rec.hand.images.iter().step_by(3).count();
    assert!(hand_board >= 10, "board seen in {hand_board} hand frames");
    assert!(
        finger_errs.len() * 10 >= hand_total * 9,
        "fingertips in {} of {hand_total}",
        finger_errs.len()
    );
    finger_errs.sort_by(f64::total_cmp);
    assert!(
        finger_errs[finger_errs.len() / 2] < 0.002,
        "median fingertip error {}",
        finger_errs[finger_errs.len() / 2]
    );
    eprintln!(
        "chest board {seen}/{total}, hand board {hand_board}/{hand_total}, fingers {}",
        finger_errs.len()
    );
}

fn max_gap_ms(stamps: &[i64]) -> f64 {
    stamps
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-6)
        .fold(0.0, f64::max)
}

#[test]
fn vio_diverged_blows_up_the_hand_covariance_and_jumps() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::VioDiverged),
        Some(10.0),
    );
    let rec = read(&out);
    assert!(rec.problems.is_empty(), "{:?}", rec.problems);
    let sigma_max = |n: Node| {
        rec.node(n)
            .odometry
            .iter()
            .map(|o| o.position_sigma_m())
            .fold(0.0, f64::max)
    };
    assert!(
        sigma_max(Node::Chest) < 0.005,
        "chest sigma {}",
        sigma_max(Node::Chest)
    );
    assert!(
        sigma_max(Node::Hand) > 0.2,
        "hand sigma {}",
        sigma_max(Node::Hand)
    );
    let jump = rec
        .hand
        .odometry
        .windows(2)
        .map(|w| {
            (w[1].world_from_imu.translation.vector - w[0].world_from_imu.translation.vector).norm()
        })
        .fold(0.0, f64::max);
    assert!(jump > 0.2, "largest hand VIO step {jump} m");
}

#[test]
fn no_board_never_shows_the_board() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::NoBoard),
        Some(10.0),
    );
    let rec = read(&out);
    let truth = truth(&out);
    assert!(truth.json["g_from_board"].is_null());
    let det = Detector::new(rec.meta.as_ref().unwrap(), &DetectConfig::default()).unwrap();
    for node in Node::ALL {
        let k = rec.node(node).intrinsics.clone().unwrap();
        let boards = rec
            .node(node)
            .images
            .iter()
            .step_by(5)
            .filter(|i| det.detect_jpeg(&i.data, &k, false).unwrap().board.is_some())
            .count();
        assert_eq!(boards, 0, "{node}");
    }
}

#[test]
fn truncated_is_cut_mid_chunk_and_keeps_what_came_before() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::Truncated),
        Some(10.0),
    );
    let rec = read(&out);
    let [damage] = rec.damage.as_slice() else {
        panic!("{:?}", rec.damage)
    };
    assert_eq!(damage.file, out.mcap);
    assert!(damage.stopped() && rec.truncated());
    let nominal = 10.0 * 30.0;
    let n = rec.chest.images.len() as f64;
    assert!(
        n > 0.3 * nominal && n < 0.8 * nominal,
        "{n} chest images survive"
    );
    // The file really is cut: a clean reader of the summary fails.
    let bytes = std::fs::read(&out.mcap).unwrap();
    assert!(mcap::read::footer(&bytes).is_err() || mcap::read::Summary::read(&bytes).is_err());
}

#[test]
fn a_damaged_chunk_is_skipped_by_its_index_and_the_rest_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::DamagedChunk),
        Some(10.0),
    );
    let bytes = std::fs::read(&out.mcap).unwrap();
    // A reader that stops at the first bad chunk keeps a fifth of the file.
    let linear = mcap::read::ChunkFlattener::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .unwrap()
    .take_while(|r| r.is_ok())
    .count();
    let rec = read(&out);
    let [damage] = rec.damage.as_slice() else {
        panic!("{:?}", rec.damage)
    };
    let chunk = damage.chunk.expect("a chunk skipped, reading went on");
    assert!(!rec.truncated());
    assert_eq!(damage.file, out.mcap);
    assert!(chunk.index > 0 && chunk.index < chunk.chunks, "{chunk:?}");
    let [from, to] = chunk.span_s;
    assert!(
        from > 0.5 && from < 4.0 && to >= from && to - from < 2.0,
        "{chunk:?}"
    );
    // Every message outside the lost range is read: the chest camera's 30 Hz less at most
    // the chunk's span.
    let nominal = rec.chest.images.len() as f64 + 30.0 * (to - from);
    assert!(
        rec.chest.images.len() as f64 > 0.9 * nominal - 2.0,
        "{} images",
        rec.chest.images.len()
    );
    let messages: usize = rec.topic_counts.values().sum();
    assert!(
        messages > 2 * linear,
        "{messages} messages, {linear} linearly"
    );
    // The metadata record and every channel survive the chunk that may have defined them.
    assert!(rec.meta.is_some(), "{:?}", rec.problems);
}

#[test]
fn time_jump_shifts_one_node() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::TimeJump),
        Some(10.0),
    );
    let rec = read(&out);
    let stamps = |n: Node| {
        rec.node(n)
            .images
            .iter()
            .map(|i| i.stamp_ns)
            .collect::<Vec<_>>()
    };
    assert!(max_gap_ms(&stamps(Node::Chest)) < 40.0);
    let gap = max_gap_ms(&stamps(Node::Hand));
    assert!((gap - 1533.0).abs() < 5.0, "hand gap {gap} ms");
    let imu: Vec<i64> = rec.hand.imu.iter().map(|i| i.stamp_ns).collect();
    assert!(max_gap_ms(&imu) > 1400.0);
}

#[test]
fn dropped_frames_loses_bursts_on_both_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let out = simulate(
        dir.path(),
        Task::TeaBagPlacement,
        Some(Fault::DroppedFrames),
        Some(10.0),
    );
    let rec = read(&out);
    for node in Node::ALL {
        let stamps: Vec<i64> = rec.node(node).images.iter().map(|i| i.stamp_ns).collect();
        let kept = stamps.len() as f64 / (out.seconds * 30.0);
        assert!(kept < 0.92 && kept > 0.4, "{node}: kept {kept}");
        assert!(
            max_gap_ms(&stamps) > 250.0,
            "{node}: largest gap {} ms",
            max_gap_ms(&stamps)
        );
        // VIO and IMU keep their rates.
        assert!((rec.node(node).imu.len() as f64 - out.seconds * 200.0).abs() < 3.0);
    }
}

#[test]
fn same_seed_same_bytes() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let oa = simulate(a.path(), Task::TurnOffTheLight, None, Some(4.0));
    let ob = simulate(b.path(), Task::TurnOffTheLight, None, Some(4.0));
    assert_eq!(
        std::fs::read(&oa.mcap).unwrap(),
        std::fs::read(&ob.mcap).unwrap()
    );
    assert_eq!(
        std::fs::read(&oa.truth_csv).unwrap(),
        std::fs::read(&ob.truth_csv).unwrap()
    );
}
