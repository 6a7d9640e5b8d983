//! End to end, the check of labels → codec → executor → robot → success: one simulated
//! demonstration of each of the paper's four tasks, ingested and labelled, replayed on the
//! simulated robot in its own scene at the paper's 142 ms latency with state matching, must
//! complete its task; every episode names its sub-goals, when each was reached.

use std::path::Path;

mod common;

use common::{json, ok};

#[test]
fn a_replayed_demonstration_of_every_task_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    let (s, c) = (p("s"), p("c"));
    ok(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "4",
        "--seed",
        "11",
        "--width",
        "320",
        "--height",
        "200",
    ]);
    let ingest = ok(&["ingest", "--catalog", &c, &s]);
    assert!(ingest.contains("4 accepted"), "{ingest}");
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "v1"]);
    ok(&[
        "label",
        "--catalog",
        &c,
        "--snapshot",
        "v1",
        "--name",
        "chest",
    ]);
    let summary = p("replay.json");
    let out = ok(&[
        "deploy",
        "sim",
        "--catalog",
        &c,
        "--policy",
        "replay:all",
        "--latency-ms",
        "142",
        "--matching",
        "state",
        "--summary",
        &summary,
    ]);
    let r = json(Path::new(&summary));
    let episodes = r["episodes"].as_array().unwrap();
    let mut tasks: Vec<&str> = episodes
        .iter()
        .map(|e| e["task"].as_str().unwrap())
        .collect();
    tasks.sort();
    assert_eq!(
        tasks,
        [
            "book_placement",
            "household_manipulation",
            "tea_bag_placement",
            "turn_off_the_light"
        ]
    );
    for e in episodes {
        assert_eq!(e["success"], true, "{e}\n{out}");
        let goals = e["goals"].as_array().unwrap();
        assert!(!goals.is_empty());
        for g in goals {
            assert!(g["reached_at_s"].as_f64().unwrap() > 0.0, "{g}");
            assert!(g["label"].as_str().is_some());
        }
        assert!(e["failure"].is_null());
    }
    assert_eq!(r["aggregate"]["successes"], 4);
    assert!(out.contains("reached press switch"), "{out}");
    // Each placement's release, in the body frame: the replays put the object on its
    // target, so the two centres agree within the placement's tolerance.
    let placements = r["aggregate"]["placements"].as_array().unwrap();
    let mut labels: Vec<&str> = placements
        .iter()
        .map(|p| p["goal"].as_str().unwrap())
        .collect();
    labels.sort();
    assert_eq!(
        labels,
        [
            "place book on mat",
            "place cup on mat",
            "place tea_bag in cup"
        ]
    );
    for p in placements {
        assert_eq!(p["releases"], 1, "{p}");
        let centre = |k: &str, axis: usize| p[k][axis]["mean"].as_f64().unwrap();
        let off = (centre("object_in_body_m", 0) - centre("target_in_body_m", 0))
            .hypot(centre("object_in_body_m", 1) - centre("target_in_body_m", 1));
        assert!(off < 0.035, "{p}");
        // The target lies ahead of the body and within the arm's reach.
        assert!((0.2..0.7).contains(&centre("target_in_body_m", 0)), "{p}");
    }
    assert!(
        out.contains("place book on mat: 1 release: the object"),
        "{out}"
    );
}
