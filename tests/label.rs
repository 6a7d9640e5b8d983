//! End-to-end: `mumi label` from a snapshot, both variants, pinned by a later snapshot; bad
//! names refused; the labels decode back to the states they were built from.

use std::path::Path;

mod common;

use common::{ok, run};
use mumi_catalog::{At, Catalog};
use mumi_labeling::{Action, State, decode};

fn list(df: &mumi_catalog::DataFrame, col: &str, row: usize) -> Vec<f64> {
    let s = df
        .column(col)
        .unwrap()
        .list()
        .unwrap()
        .get_as_series(row)
        .unwrap();
    s.f64().unwrap().iter().map(|v| v.unwrap()).collect()
}

#[test]
fn label_sets_from_snapshots() {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("s").display().to_string();
    let c = dir.path().join("c").display().to_string();
    ok(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "2",
        "--seed",
        "4",
        "--seconds",
        "10",
    ]);
    ok(&["ingest", "--catalog", &c, &s]);
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "raw"]);
    let out = ok(&[
        "label",
        "--catalog",
        &c,
        "--snapshot",
        "raw",
        "--frame",
        "chest",
        "--name",
        "chest-v1",
    ]);
    assert!(out.contains("2 sessions"), "{out}");
    assert!(out.contains("(under 0.03)"), "{out}");
    ok(&[
        "label",
        "--catalog",
        &c,
        "--snapshot",
        "raw",
        "--frame",
        "global",
        "--name",
        "global-v1",
    ]);

    // Refusals, each naming what is wrong.
    for (args, needle) in [
        (vec!["--snapshot", "raw", "--name", "chest-v1"], "chest-v1"),
        (vec!["--snapshot", "nope", "--name", "x"], "nope"),
        (
            vec!["--snapshot", "raw", "--name", "y", "--frame", "hip"],
            "hip",
        ),
    ] {
        let mut a = vec!["label", "--catalog", &c];
        a.extend(args.iter().copied());
        let out = run(&a);
        assert!(!out.status.success());
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(needle),
            "{a:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    ok(&["catalog", "--catalog", &c, "snapshot", "create", "train"]);
    let cat = Catalog::open(Path::new(&c)).unwrap();
    let train = At::Snapshot("train".into());
    assert_eq!(
        cat.label_sets(&train).unwrap(),
        vec!["chest-v1", "global-v1"]
    );
    // The first snapshot predates the labels.
    assert!(
        cat.label_sets(&At::Snapshot("raw".into()))
            .unwrap()
            .is_empty()
    );
    let labels = cat.labels(&train, "chest-v1").unwrap();
    // One label row per frame of each session's task segment (the board gestures around it
    // anchor the session but are not part of the task).
    let sessions = cat.sessions(&train).unwrap();
    let mut in_segments = 0;
    let mut all_frames = 0;
    for i in 0..sessions.height() {
        let id = sessions
            .column("session_id")
            .unwrap()
            .str()
            .unwrap()
            .get(i)
            .unwrap();
        let bound = |c: &str| sessions.column(c).unwrap().i64().unwrap().get(i).unwrap();
        let (a, b) = (bound("task_start_ns"), bound("task_end_ns"));
        assert!(a < b, "{id}: segment {a}..{b}");
        let f = cat.frames(&train, Some(id), false).unwrap();
        let t = f.column("t_ns").unwrap().i64().unwrap().clone();
        in_segments += t.iter().flatten().filter(|t| (a..=b).contains(t)).count();
        all_frames += f.height();
    }
    assert_eq!(labels.height(), in_segments);
    assert!(
        labels.height() < all_frames && labels.height() * 2 > all_frames,
        "{} of {all_frames} frames labelled",
        labels.height()
    );

    // The actions decode back to the states, session by session (in f32, as a policy sees them).
    let sessions = labels.column("session_id").unwrap().str().unwrap().clone();
    let mut start = 0;
    while start < labels.height() {
        let id = sessions.get(start).unwrap().to_owned();
        let end = (start..labels.height())
            .find(|&i| sessions.get(i) != Some(id.as_str()))
            .unwrap_or(labels.height());
        let s0 = State::from_slice(&list(&labels, "state", start)).unwrap();
        let actions: Vec<Action> = (start..end - 1)
            .map(|i| {
                Action::from_slice(
                    &list(&labels, "action", i)
                        .iter()
                        .map(|&x| f64::from(x as f32))
                        .collect::<Vec<_>>(),
                )
                .unwrap()
            })
            .collect();
        let decoded = decode(&s0, &actions);
        for (k, d) in decoded.iter().enumerate() {
            let s = State::from_slice(&list(&labels, "state", start + k + 1)).unwrap();
            assert!(
                (d.hand_p_m - s.hand_p_m).norm() < 1e-4
                    && (d.base.translation() - s.base.translation()).norm() < 1e-4
            );
        }
        start = end;
    }
    // The statistics and the vectors' names are the set's one `label_sets` row, not its rows'.
    assert_eq!(
        labels.column("stats").unwrap().null_count(),
        labels.height()
    );
    let set = cat.label_set(&train, "chest-v1").unwrap();
    let stats: mumi_labeling::Stats = serde_json::from_str(&set.header.stats_json).unwrap();
    assert_eq!(stats.action.min.len(), 11);
    assert_eq!(set.header.state_names, mumi_labeling::STATE_NAMES);
    assert_eq!(set.header.action_names, mumi_labeling::ACTION_NAMES);
    let infos = cat.label_set_infos(&train).unwrap();
    assert_eq!(infos[0].frames, labels.height());
    assert_eq!(infos[0].sessions, sessions_labelled(&labels));
}

fn sessions_labelled(labels: &mumi_catalog::DataFrame) -> usize {
    labels.column("session_id").unwrap().n_unique().unwrap()
}
