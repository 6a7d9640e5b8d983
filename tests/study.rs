//! End to end: a short `mumi study` (one task, two trials, the tiny recipe) on three simulated
//! demonstrations builds and pins its label sets, trains the four networks, runs all seven
//! rows from the same seeds and writes the table; the same seed reproduces every trial (with
//! one trial at a time instead of one per core, too); a study folder is not overwritten, nor
//! continued with other settings; a run folder is ordinary `mumi train` output.

use std::path::Path;

mod common;

use common::{fails, json, ok};

const ROWS: [&str; 7] = [
    "act-global",
    "act-chest",
    "dp-global",
    "dp-chest",
    "mobile-umi",
    "no-decoupling",
    "no-latency-compensation",
];

fn study(c: &str, out: &str, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = [
        "study",
        "--catalog",
        c,
        "--snapshot",
        "v1",
        "--out",
        out,
        "--tasks",
        "turn_off_the_light",
        "--trials",
        "2",
        "--recipe",
        "tiny",
        "--steps",
        "10",
        "--max-s",
        "5",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_short_study_runs_every_row_and_reproduces_its_trials() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    let (s, c) = (p("s"), p("c"));
    ok(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "3",
        "--seed",
        "4",
        "--task",
        "turn_off_the_light",
        "--width",
        "160",
        "--height",
        "100",
    ]);
    ok(&["ingest", "--catalog", &c, &s]);
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "v1"]);

    let out = p("study");
    let console = ok(&args(&study(&c, &out, &[])));
    assert!(console.contains("Mobile UMI (Ours)"), "{console}");
    assert!(console.contains("14 trials"), "{console}");

    // The label sets the study built are pinned by their own snapshots.
    let labels = ok(&["catalog", "--catalog", &c, "labels"]);
    for set in [
        "study-turn_off_the_light-chest",
        "study-turn_off_the_light-global",
    ] {
        assert!(labels.contains(set), "{labels}");
    }

    let r = json(&Path::new(&out).join("study.json"));
    let rows: Vec<&str> = r["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["row"].as_str().unwrap())
        .collect();
    assert_eq!(rows, ROWS);
    assert_eq!(r["cells"].as_array().unwrap().len(), 7);
    assert_eq!(r["table"].as_array().unwrap().len(), 7);
    let networks = r["networks"].as_array().unwrap();
    assert_eq!(networks.len(), 4);
    let trials = r["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 14);
    for (i, t) in trials.iter().enumerate() {
        // Every row meets the same two seeds, in order.
        assert_eq!(t["row"].as_str().unwrap(), ROWS[i / 2]);
        assert_eq!(t["seed"].as_u64().unwrap(), 1000 + (i % 2) as u64);
        let total = t["latency_ms"]["total"]["mean"].as_f64().unwrap();
        assert!((total - 142.0).abs() < 1e-6, "{t}");
        if !t["success"].as_bool().unwrap() {
            assert!(t["failed_goal"].is_string(), "{t}");
        }
    }
    // Each row's matching is its definition's.
    let matching = |row: &str| {
        r["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["row"] == row)
            .map(|x| x["matching"].as_str().unwrap().to_string())
            .unwrap()
    };
    assert_eq!(matching("mobile-umi"), "state");
    assert_eq!(matching("dp-chest"), "time");
    assert_eq!(matching("no-latency-compensation"), "none");
    // What the task ran with: the tiny recipe's settings, the study's steps over them.
    let recipes = r["recipes"].as_array().unwrap();
    assert_eq!(recipes.len(), 1);
    assert_eq!(recipes[0]["task"], "turn_off_the_light");
    let recipe = &recipes[0]["recipe"];
    assert_eq!(recipe["steps"].as_u64(), Some(10));
    assert_eq!(recipe["executed"].as_u64(), Some(2));
    assert_eq!(recipe["draws"].as_u64(), Some(1));
    assert_eq!(recipe["hand_anchor"], "measured");

    let md = std::fs::read_to_string(Path::new(&out).join("study.md")).unwrap();
    for title in [
        "ACT (global label)",
        "Diffusion Policy (chest-relative label)",
        "w/o Latency Compensation",
        "Turn off the light",
        "(90)",
    ] {
        assert!(md.contains(title), "{title} missing from:\n{md}");
    }
    let html = std::fs::read_to_string(Path::new(&out).join("study.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("Mobile UMI"));
    for row in ROWS {
        let rrd = Path::new(&out).join(format!("recordings/turn_off_the_light/{row}.rrd"));
        assert!(rrd.metadata().unwrap().len() > 1000, "{rrd:?}");
    }

    // A study folder is not overwritten, nor continued with other settings.
    let e = fails(&args(&study(&c, &out, &[])));
    assert!(e.contains("--resume"), "{e}");
    let e = fails(&args(&study(&c, &out, &["--resume", "--executed", "8"])));
    assert!(e.contains("T_a"), "{e}");

    // The same seed reproduces every trial: the trainings reused, the trials rerun one at a
    // time.
    let again = p("again");
    std::fs::create_dir_all(&again).unwrap();
    for f in ["plan.json", "runs"] {
        let to = Path::new(&again).join(f);
        let from = Path::new(&out).join(f);
        let cp = std::process::Command::new("cp")
            .args(["-r", &from.display().to_string(), &to.display().to_string()])
            .status()
            .unwrap();
        assert!(cp.success());
    }
    let console = ok(&args(&study(
        &c,
        &again,
        &["--resume", "--jobs", "1", "--no-recordings"],
    )));
    assert!(console.contains("trained"), "{console}");
    let r2 = json(&Path::new(&again).join("study.json"));
    assert_eq!(r2["trials"], r["trials"]);
    assert_eq!(r2["cells"], r["cells"]);

    // A study's run folder is ordinary training output.
    let run = Path::new(&out).join("runs/turn_off_the_light/dp-global");
    let summary = p("deploy.json");
    ok(&[
        "deploy",
        "sim",
        "--run",
        &run.display().to_string(),
        "--latency-ms",
        "142",
        "--max-s",
        "2",
        "--summary",
        &summary,
    ]);
    let s = json(Path::new(&summary));
    assert_eq!(s["episodes"][0]["task"], "turn_off_the_light");
}
