//! The shared fixtures — sessions written by an independent ROS 2 MCAP encoder — decode with
//! the project's reader, and their counts, rates, stamps, extrinsics and metadata match
//! `fixtures/README.md` and `*.truth.json`.

use std::path::{Path, PathBuf};

use approx::assert_relative_eq;
use mumi_session::{Node, Recording, TopicNames, read_recording};
use nalgebra::{Matrix4, Rotation3};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

fn truth_matrix(json: &serde_json::Value, key: &str) -> Matrix4<f64> {
    let rows = json[key].as_array().expect(key);
    Matrix4::from_fn(|r, c| rows[r][c].as_f64().expect("number"))
}

fn check(rec: &Recording, seconds: f64, truth_json: &Path) {
    assert!(rec.problems.is_empty(), "problems: {:?}", rec.problems);
    assert!(rec.damage.is_empty(), "damage: {:?}", rec.damage);
    let frames = (seconds * 30.0).round() as usize;
    let imu = (seconds * 200.0).round() as usize;
    for node in Node::ALL {
        let n = rec.node(node);
        assert_eq!(n.images.len(), frames, "{node} images");
        assert_eq!(n.imu.len(), imu, "{node} imu");
        assert_eq!(n.odometry.len(), frames, "{node} odometry");
        // 30 Hz images, 200 Hz IMU: mean period from first to last stamp.
        let period = |stamps: Vec<i64>| {
            (stamps[stamps.len() - 1] - stamps[0]) as f64 / (stamps.len() - 1) as f64
        };
        assert_relative_eq!(
            period(n.images.iter().map(|i| i.stamp_ns).collect()),
            1e9 / 30.0,
            max_relative = 1e-3
        );
        assert_relative_eq!(
            period(n.imu.iter().map(|i| i.stamp_ns).collect()),
            5e6,
            max_relative = 1e-3
        );
        assert!(
            n.images
                .iter()
                .all(|i| i.format == "jpeg" && i.data.starts_with(&[0xff, 0xd8]))
        );
        let k = n.intrinsics.as_ref().expect("camera info");
        assert_eq!((k.width, k.height), (640, 400));
        assert_relative_eq!(k.fx, 380.0);
        assert_eq!(
            n.world_frame.as_deref(),
            Some(format!("{node}_vio_world").as_str())
        );
        assert_eq!(n.imu_frame.as_deref(), Some(format!("{node}_imu").as_str()));
    }
    // The hand clock runs 7 ms behind the chest.
    let t0 = 1_765_526_400_000_000_000_i64;
    assert_eq!(rec.chest.images[0].stamp_ns, t0);
    assert_eq!(rec.hand.images[0].stamp_ns, t0 + 7_000_000);
    assert_eq!(
        rec.hand.imu[0].stamp_ns - rec.chest.imu[0].stamp_ns,
        7_000_000
    );

    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(truth_json).unwrap()).unwrap();
    for (node, key) in [
        (Node::Chest, "chest_imu_from_cam"),
        (Node::Hand, "hand_imu_from_cam"),
    ] {
        let expect = truth_matrix(&truth, key);
        let got = rec
            .node(node)
            .imu_from_camera
            .expect("extrinsic")
            .to_homogeneous();
        // The fixture's JSON rounds rotations slightly differently from the TF quaternion.
        assert_relative_eq!(got, expect, epsilon = 1e-6);
        let r = Rotation3::from_matrix_unchecked(got.fixed_view::<3, 3>(0, 0).into_owned());
        assert!(r.angle() < 0.02);
    }

    let meta = rec.meta.as_ref().expect("metadata");
    assert_eq!(meta.task, "tea_bag_placement");
    assert_eq!(meta.operator, "synthetic");
    assert_eq!(meta.board.dictionary, "DICT_4X4_50");
    assert_eq!((meta.board.squares_x, meta.board.squares_y), (5, 7));
    assert_relative_eq!(meta.board.square_m, 0.10);
    assert_relative_eq!(meta.board.marker_m, 0.075);
    assert_eq!(meta.finger_marker_ids, [40, 41]);
    assert_relative_eq!(meta.finger_marker_m, 0.016);
    assert_relative_eq!(meta.gripper_open_m, 0.100);
    assert_relative_eq!(meta.gripper_closed_m, 0.030);
    assert_eq!(rec.content_hash.len(), 64);
}

#[test]
fn session_a_single_mcap_zstd() {
    let path = fixtures().join("session-a.mcap");
    let rec = read_recording(&path, &TopicNames::default()).unwrap();
    check(&rec, 3.0, &fixtures().join("session-a.truth.json"));
    assert_eq!(rec.files, vec![path]);
    assert_eq!(rec.topic_counts.values().sum::<usize>(), 1563);
}

#[test]
fn session_b_rosbag2_folder_lz4() {
    let path = fixtures().join("session-b");
    let rec = read_recording(&path, &TopicNames::default()).unwrap();
    check(&rec, 4.0, &fixtures().join("session-b.truth.json"));
    assert_eq!(rec.files, vec![path.join("session-b_0.mcap")]);
    // metadata.yaml's message count.
    assert_eq!(rec.topic_counts.values().sum::<usize>(), 2083);
}

#[test]
fn finds_both_fixture_sessions_in_the_folder() {
    let found = mumi_session::find_sessions(&fixtures()).unwrap().sessions;
    let names: Vec<_> = found
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["session-a.mcap", "session-b"]);
}

#[test]
fn renamed_topics_report_what_is_missing() {
    let topics: TopicNames = toml::from_str("imu = \"/{node}/imu0\"").unwrap();
    let rec = read_recording(&fixtures().join("session-a.mcap"), &topics).unwrap();
    let problems: Vec<String> = rec.problems.iter().map(|p| p.to_string()).collect();
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(
        problems[0].contains("/chest/imu0") && problems[0].contains("session-a.mcap"),
        "{problems:?}"
    );
    assert!(rec.ignored_topics.contains_key("/chest/camera/imu"));
}

/// Truth rows of a fixture: (t_ns, chest pose in G, finger distance).
fn truth_rows(csv: &Path) -> Vec<(i64, nalgebra::Isometry3<f64>, f64)> {
    let text = std::fs::read_to_string(csv).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            let pose = nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::new(v[1], v[2], v[3]),
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    v[4], v[5], v[6], v[7],
                )),
            );
            (
                line.split(',').next().unwrap().parse().unwrap(),
                pose,
                v[26],
            )
        })
        .collect()
}

#[test]
fn fixture_board_and_fingertips_detect_against_truth() {
    use mumi_ingest::{DetectConfig, Detector};
    let rec = read_recording(&fixtures().join("session-a.mcap"), &TopicNames::default()).unwrap();
    let truth = truth_rows(&fixtures().join("session-a.truth.csv"));
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("session-a.truth.json")).unwrap(),
    )
    .unwrap();
    let g_from_board = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(
            truth_matrix(&json, "g_from_board")
                .fixed_view::<3, 1>(0, 3)
                .into_owned(),
        ),
        nalgebra::UnitQuaternion::from_matrix(
            &truth_matrix(&json, "g_from_board")
                .fixed_view::<3, 3>(0, 0)
                .into_owned(),
        ),
    );
    let nearest = |t: i64| truth.iter().min_by_key(|r| (r.0 - t).abs()).unwrap();
    let det = Detector::new(rec.meta.as_ref().unwrap(), &DetectConfig::default()).unwrap();
    let k = rec.chest.intrinsics.as_ref().unwrap();
    let mut seen = 0;
    let mut err_m = Vec::new();
    for img in &rec.chest.images {
        if let Some(b) = det.detect_jpeg(&img.data, k, false).unwrap().board {
            seen += 1;
            let (_, g_from_chest, _) = nearest(img.stamp_ns);
            let expect = g_from_chest.inverse() * g_from_board;
            err_m.push((b.camera_from_board.translation.vector - expect.translation.vector).norm());
        }
    }
    assert!(
        seen * 10 >= rec.chest.images.len() * 8,
        "board in {seen} of {} chest frames",
        rec.chest.images.len()
    );
    let mean_err = err_m.iter().sum::<f64>() / err_m.len() as f64;
    assert!(mean_err < 0.02, "mean board position error {mean_err} m");

    let kh = rec.hand.intrinsics.as_ref().unwrap();
    let mut finger_err = Vec::new();
    for img in &rec.hand.images {
        if let Some(f) = det.detect_jpeg(&img.data, kh, true).unwrap().fingers {
            finger_err.push((f.distance_m - nearest(img.stamp_ns).2).abs());
        }
    }
    assert!(
        finger_err.len() * 10 >= rec.hand.images.len() * 9,
        "fingertips in {} frames",
        finger_err.len()
    );
    let mean = finger_err.iter().sum::<f64>() / finger_err.len() as f64;
    assert!(mean < 0.002, "mean fingertip distance error {mean} m");
}
