//! End-to-end: `mumi deploy sim` with a replayed session and with a trained run (summary JSON,
//! Rerun recording), the run as a shadow beside a replay, and `mumi deploy robot --dry-run`
//! writing the AgileX frames it would send as a candump log.

use std::collections::HashMap;
use std::path::Path;

mod common;

use common::{json, ok, pinned_labels, run};

#[test]
fn deploy_replay_and_run_in_sim_and_dry_run_on_the_robot() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    let c = pinned_labels(d);
    let ls = ok(&["catalog", "--catalog", &c, "ls", "--json"]);
    let rows: serde_json::Value = serde_json::from_str(&ls).unwrap();
    let id = rows[0]["session_id"].as_str().unwrap().to_owned();

    // Replay: every summary field, per episode and aggregated.
    let (summary, rrd, trace) = (p("replay.json"), p("replay.rrd"), p("replay.jsonl"));
    let replay = format!("replay:{}", &id[..8]);
    let text = ok(&[
        "deploy",
        "sim",
        "--catalog",
        &c,
        "--policy",
        &replay,
        "--episodes",
        "2",
        "--latency-ms",
        "142",
        "--summary",
        &summary,
        "--rrd",
        &rrd,
        "--trace",
        &trace,
    ]);
    assert!(text.contains("2 episodes"), "{text}");
    let r = json(Path::new(&summary));
    assert_eq!(r["episodes"].as_array().unwrap().len(), 2);
    for obj in [&r["episodes"][0], &r["aggregate"]] {
        for key in [
            "success",
            "duration_s",
            "i_star_mean",
            "i_star_std",
            "dropped_per_splice",
            "backward_corrections",
            "max_jerk",
            "tracking_rmse_m",
            "deadline_misses",
        ] {
            assert!(!obj[key].is_null(), "{key} missing in {obj}");
        }
        for part in ["input", "network", "dispatch", "total"] {
            assert!(
                obj["latency_ms"][part]["mean"].is_number(),
                "{part} in {obj}"
            );
            assert!(obj["latency_ms"][part]["std"].is_number());
        }
    }
    let total = r["aggregate"]["latency_ms"]["total"]["mean"]
        .as_f64()
        .unwrap();
    assert!((total - 142.0).abs() < 1.0, "{total}");
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    // The trace: a tick line per control tick of each episode, in the room frame.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    for (k, episode) in r["episodes"].as_array().unwrap().iter().enumerate() {
        let ticks = lines
            .iter()
            .filter(|l| l["episode"] == k && l["grip_m"].is_array())
            .count();
        let expected = episode["duration_s"].as_f64().unwrap() / 0.1;
        assert!(
            (ticks as f64 - expected).abs() < 1.5,
            "{ticks} ticks, {expected}"
        );
    }
    assert!(
        !run(&["deploy", "sim", "--catalog", &c, "--policy", "replay:zzz"])
            .status
            .success()
    );

    // SIGTERM in real time: the episode under way stops, the rest are not run, the run exits
    // non-zero and its summary says so, leaving the interrupted episode out of the aggregate.
    let stopped = p("stopped.json");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args([
            "deploy",
            "sim",
            "--catalog",
            &c,
            "--policy",
            &replay,
            "--episodes",
            "3",
            "--realtime",
            "--summary",
            &stopped,
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{e}");
    assert!(e.contains("emergency stop"), "{e}");
    let s = json(Path::new(&stopped));
    assert_eq!(s["interrupted"]["episode"], 0, "{s}");
    assert_eq!(s["interrupted"]["not_run"], 2, "{s}");
    assert_eq!(s["episodes"][0]["outcome"], "stopped");
    assert_eq!(s["aggregate"]["episodes"], 0);

    // A trained run, closed loop in sim, then the dry run on the robot.
    let cfg = d.join("train.toml");
    std::fs::write(
        &cfg,
        "epochs = 1\nbatch_size = 16\nimage_resize = 36\nimage_crop = 32\n\
         [policy]\nencoder_width = 16\n[policy.unet]\ndown_dims = [32, 64]\nkernel = 3\nstep_embed_dim = 32\n",
    )
    .unwrap();
    let run_dir = p("run");
    ok(&[
        "train",
        "--catalog",
        &c,
        "--snapshot",
        "pinned",
        "--labels",
        "chest",
        "--out",
        &run_dir,
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let learned = p("learned.json");
    ok(&[
        "deploy",
        "sim",
        "--run",
        &run_dir,
        "--task",
        "turn_off_the_light",
        "--max-s",
        "5",
        // The paper's latency in simulated time: the measured one depends on what else the
        // machine runs.
        "--latency-ms",
        "142",
        "--summary",
        &learned,
    ]);
    let l = json(Path::new(&learned));
    assert!(l["episodes"][0]["splices"].as_u64().unwrap() >= 3, "{l}");

    // The run in an ensemble with itself (two members, two noises); a member that is not
    // a run is named.
    let ensemble = |member: &str| {
        run(&[
            "deploy",
            "sim",
            "--run",
            &run_dir,
            "--ensemble",
            member,
            "--task",
            "turn_off_the_light",
            "--max-s",
            "3",
            "--latency-ms",
            "142",
        ])
    };
    let out = ensemble(&run_dir);
    let text = String::from_utf8_lossy(&out.stdout);
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}{e}");
    assert!(text.contains("an ensemble of 2 runs"), "{text}");
    let out = ensemble("/nonexistent/member");
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("/nonexistent/member"), "{e}");

    // The run as a shadow beside the replay: asked every observation, never executed, its
    // errors against the replay's chunks in the summary.
    let shadowed = p("shadow.json");
    let text = ok(&[
        "deploy",
        "sim",
        "--catalog",
        &c,
        "--policy",
        &replay,
        "--shadow",
        &run_dir,
        "--max-s",
        "5",
        "--latency-ms",
        "142",
        "--summary",
        &shadowed,
    ]);
    assert!(text.contains("shadow"), "{text}");
    let s = json(Path::new(&shadowed));
    let splices = s["episodes"][0]["splices"].as_u64().unwrap();
    assert!(splices >= 3, "{s}");
    // Every chunk the replay answered was asked of the shadow (the last may land after the
    // episode's end, unspliced).
    let asked = s["shadow"]["samples"].as_u64().unwrap();
    assert!((splices..=splices + 1).contains(&asked), "{s}");
    assert!(s["shadow"]["hand_mm"].as_f64().unwrap() > 0.0, "{s}");

    let out = run(&[
        "deploy",
        "robot",
        "--run",
        &run_dir,
        "--base-can",
        "can0",
        "--arm-can",
        "can1",
    ]);
    // On hardware the cameras come first: a missing one is named before any bus is opened.
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("--chest-camera"), "{e}");
    let out = run(&[
        "deploy",
        "robot",
        "--run",
        &run_dir,
        "--base-can",
        "can0",
        "--arm-can",
        "can1",
        "--chest-camera",
        "/nonexistent/chest.mp4",
        "--hand-camera",
        "/nonexistent/hand.mp4",
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("/nonexistent/chest.mp4"), "{e}");

    let dump = p("robot.candump");
    ok(&[
        "deploy",
        "robot",
        "--run",
        &run_dir,
        "--base-can",
        "can0",
        "--arm-can",
        "can1",
        "--dry-run",
        "--candump",
        &dump,
        "--max-s",
        "2",
    ]);
    let text = std::fs::read_to_string(&dump).unwrap();
    let mut per_id: HashMap<(String, u16), usize> = HashMap::new();
    let mut stamps = Vec::new();
    for line in text.lines() {
        let (t, iface, f) = mumi_deploy::can::CanFrame::parse_candump(line)
            .unwrap_or_else(|| panic!("not a candump line: {line:?}"));
        assert_eq!(f.data.len(), 8, "{line}");
        stamps.push(t);
        *per_id.entry((iface, f.id)).or_default() += 1;
    }
    let n = |iface: &str, id: u16| per_id.get(&(iface.into(), id)).copied().unwrap_or(0);
    assert_eq!(n("can0", 0x421), 1, "{per_id:?}");
    assert_eq!(n("can1", 0x471), 1);
    assert_eq!(n("can1", 0x151), 1);
    // Motion commands at ≥ 50 Hz over the 2 s (ticks and keep-alives).
    assert!(n("can0", 0x111) >= 90, "{} motion frames", n("can0", 0x111));
    for id in [0x152, 0x153, 0x154, 0x159] {
        assert!(n("can1", id) >= 15, "{id:#x}: {}", n("can1", id));
    }
    assert_eq!(n("can1", 0x150), 1); // the emergency stop at the end
    // The log ends with the base commanded to zero, so replaying it onto a bus stops the
    // robot.
    let last_base = text
        .lines()
        .rev()
        .filter_map(mumi_deploy::can::CanFrame::parse_candump)
        .find(|(_, iface, f)| iface == "can0" && f.id == 0x111)
        .map(|(_, _, f)| f.data)
        .unwrap();
    assert_eq!(last_base, vec![0; 8]);
    assert!(stamps.windows(2).all(|w| w[1] >= w[0]));
}
