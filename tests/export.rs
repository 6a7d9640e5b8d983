//! `mumi export lerobot` on a pinned label set: the LeRobot v3.0 layout, its metadata, every
//! frame's action and state as the label set's, the videos one frame per row at the grid
//! rate, and a refusal to write into a folder that holds something. (LeRobot itself loading
//! the export is `make lerobot-check`: it needs PyTorch and the `lerobot` package.)

use std::path::Path;

use mumi_catalog::{At, Catalog};
use opencv::prelude::*;
use polars::prelude::*;

mod common;

use common::{fails, json, ok, pinned_labels};

fn parquet(path: &Path) -> DataFrame {
    ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap()
}

fn floats(df: &DataFrame, column: &str) -> Vec<Vec<f32>> {
    let s = df.column(column).unwrap().as_materialized_series().clone();
    let inner = s.array().unwrap().get_inner();
    let flat: Vec<f32> = inner.f32().unwrap().into_no_null_iter().collect();
    flat.chunks(11).map(<[f32]>::to_vec).collect()
}

#[test]
fn a_pinned_label_set_exports_as_a_lerobot_v3_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = pinned_labels(d);
    let out = d.join("lerobot");
    let o = out.display().to_string();
    let export = [
        "export",
        "lerobot",
        "--catalog",
        &c,
        "--snapshot",
        "pinned",
        "--labels",
        "chest",
        "--out",
        &o,
    ];
    let text = ok(&export);
    assert!(text.contains("2 episodes"), "{text}");

    let set = Catalog::open(Path::new(&c))
        .unwrap()
        .label_set(&At::Snapshot("pinned".into()), "chest")
        .unwrap();
    let info = json(&out.join("meta/info.json"));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 2);
    assert_eq!(info["total_frames"], set.rows.len());
    assert_eq!(info["mumi"]["snapshot"], "pinned");
    assert_eq!(info["mumi"]["label_set"], "chest");
    assert_eq!(info["mumi"]["hand_frame"], "chest");
    let features = &info["features"];
    assert_eq!(features["action"]["names"][0], "base_dx_m");
    assert_eq!(features["observation.state"]["names"][10], "gripper");
    assert_eq!(features["observation.images.hand"]["dtype"], "video");
    for key in [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ] {
        assert_eq!(features[key]["shape"][0], 1, "{key}");
    }
    let stats = json(&out.join("meta/stats.json"));
    assert_eq!(stats["action"]["mean"].as_array().unwrap().len(), 11);
    let mean = &stats["observation.images.chest"]["mean"];
    assert_eq!(mean.as_array().unwrap().len(), 3, "per channel, (3, 1, 1)");
    assert!((0.0..=1.0).contains(&mean[0][0][0].as_f64().unwrap()));

    // Every frame's action and state are the label set's, in float32, in episode order.
    let data = parquet(&out.join("data/chunk-000/file-000.parquet"));
    assert_eq!(data.height(), set.rows.len());
    let action = floats(&data, "action");
    let state = floats(&data, "observation.state");
    for (i, row) in set.rows.iter().enumerate() {
        let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
        assert_eq!(action[i], f(&row.action), "frame {i}");
        assert_eq!(state[i], f(&row.state), "frame {i}");
    }
    let episodes = parquet(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    assert_eq!(episodes.height(), 2);
    let from: Vec<i64> = episodes
        .column("dataset_from_index")
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    let length: Vec<i64> = episodes
        .column("length")
        .unwrap()
        .i64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    assert_eq!(from, [0, length[0]]);
    // Per-episode image stats, (3, 1, 1) per channel as LeRobot writes them; their
    // frame-weighted means are stats.json's.
    let means = episodes
        .column("stats/observation.images.chest/mean")
        .unwrap()
        .as_materialized_series()
        .clone();
    let episode_mean = |e: usize, ch: usize| -> f64 {
        let per_channel = means.list().unwrap().get_as_series(e).unwrap();
        let row = per_channel.list().unwrap().get_as_series(ch).unwrap();
        let v = row.list().unwrap().get_as_series(0).unwrap();
        v.f64().unwrap().get(0).unwrap()
    };
    let counts = episodes
        .column("stats/observation.images.chest/count")
        .unwrap()
        .as_materialized_series()
        .clone();
    let count = |e: usize| -> f64 {
        let c = counts.list().unwrap().get_as_series(e).unwrap();
        c.f64().unwrap().get(0).unwrap()
    };
    assert_eq!([count(0), count(1)], [length[0] as f64, length[1] as f64]);
    for ch in 0..3 {
        let m = (episode_mean(0, ch) * count(0) + episode_mean(1, ch) * count(1))
            / (count(0) + count(1));
        let want = stats["observation.images.chest"]["mean"][ch][0][0]
            .as_f64()
            .unwrap();
        assert!(
            (0.0..=1.0).contains(&m) && (m - want).abs() < 1e-9,
            "{m} vs {want}"
        );
    }
    assert_eq!(
        (length[0] + length[1]) as usize,
        set.rows.len(),
        "the episodes cover the frames"
    );
    // The two sessions are two tasks (the simulator cycles through them).
    let tasks = parquet(&out.join("meta/tasks.parquet"));
    assert_eq!(tasks.height(), 2);
    assert_eq!(info["total_tasks"], 2);

    // One video frame per row, at the grid rate, per episode and camera.
    for cam in ["chest", "hand"] {
        for (e, n) in length.iter().enumerate() {
            let path = out.join(format!(
                "videos/observation.images.{cam}/chunk-000/file-{e:03}.mp4"
            ));
            let cap = opencv::videoio::VideoCapture::from_file(
                path.as_os_str(),
                opencv::videoio::CAP_ANY,
            )
            .unwrap();
            assert!(cap.is_opened().unwrap(), "{path:?}");
            let count = cap.get(opencv::videoio::CAP_PROP_FRAME_COUNT).unwrap();
            let fps = cap.get(opencv::videoio::CAP_PROP_FPS).unwrap();
            assert_eq!(count as i64, *n, "{path:?}");
            assert!((fps - 10.0).abs() < 1e-6, "{path:?}: {fps} fps");
        }
    }

    // A folder that holds something is not overwritten.
    let e = fails(&export);
    assert!(e.contains("not empty"), "{e}");
}
