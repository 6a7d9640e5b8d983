//! End-to-end: `mumi train` on two simulated sessions. The tiny network overfits them (loss
//! and DDIM chunks against labels); one snapshot and seed give bit-identical weights, also
//! through `--resume` (also after a kill between a checkpoint and its run.json) and after
//! more sessions land in the catalog; bad snapshots, label sets
//! and run folders are refused; `eval offline` and `bench policy` read the run.

use std::path::Path;

mod common;

use common::{fails, json, ok, pinned_labels};

fn ok_v(args: &[String]) -> String {
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn fails_v(args: &[String]) -> String {
    fails(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The tiny preset at 32² images and batch 32, `epochs` long, trained on both sessions.
fn config(dir: &Path, name: &str, epochs: usize) -> String {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!(
            "epochs = {epochs}\nbatch_size = 32\nlr = 2e-3\nwarmup_steps = 20\n\
             image_resize = 36\nimage_crop = 32\nval_fraction = 0.0\n\
             [policy]\nencoder_width = 16\n\
             [policy.unet]\ndown_dims = [32, 64]\nkernel = 3\nstep_embed_dim = 32\n"
        ),
    )
    .unwrap();
    p.display().to_string()
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}

/// The one checkpoint a committed run folder holds.
fn checkpoint(run: &Path) -> std::path::PathBuf {
    let states: Vec<_> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with("train_state") && n.ends_with(".safetensors")
        })
        .collect();
    assert_eq!(states.len(), 1, "{run:?}: {states:?}");
    states[0].clone()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn train_overfits_and_reruns_are_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = pinned_labels(d);

    // Refusals name what does not resolve.
    let short = config(d, "short.toml", 2);
    let out = |name: &str| d.join(name).display().to_string();
    let train = |snapshot: &str, labels: &str, run: &str, extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "train",
            "--catalog",
            &c,
            "--snapshot",
            snapshot,
            "--labels",
            labels,
            "--out",
            run,
            "--config",
            &short,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let e = fails_v(&train("nope", "chest", &out("x"), &[]));
    assert!(e.contains("nope"), "{e}");
    let e = fails_v(&train("pinned", "missing", &out("x"), &[]));
    assert!(e.contains("missing"), "{e}");
    // The labels were made after snapshot raw: raw does not pin them.
    let e = fails_v(&train("raw", "chest", &out("x"), &[]));
    assert!(e.contains("chest"), "{e}");

    // Bit-identical reruns, through --resume too.
    let go = |run: &str, extra: &[&str]| ok_v(&train("pinned", "chest", run, extra));
    let (a, b, r) = (out("a"), out("b"), out("r"));
    go(&a, &[]);
    go(&b, &[]);
    let model = |run: &str| bytes(&Path::new(run).join("model.safetensors"));
    let state = |run: &str| bytes(&checkpoint(Path::new(run)));
    assert!(
        model(&a) == model(&b),
        "two runs of one snapshot and seed differ"
    );
    assert!(state(&a) == state(&b));
    go(&r, &["--stop-after-epochs", "1"]);
    assert_eq!(
        json(&Path::new(&r).join("run.json"))["progress"]["epochs_done"],
        1
    );
    assert!(model(&r) != model(&a));
    let e = fails_v(&train("pinned", "chest", &r, &[]));
    assert!(e.contains("--resume"), "{e}");
    // Killed after the next checkpoint was written but before run.json named it: run.json
    // still names the first epoch's, which is still there, and the run resumes from it.
    let k = out("killed");
    let first = checkpoint(Path::new(&r));
    let run_json = bytes(&Path::new(&r).join("run.json"));
    copy_dir(Path::new(&r), Path::new(&k));
    go(&k, &["--resume"]);
    assert!(!Path::new(&k).join(first.file_name().unwrap()).exists());
    std::fs::write(Path::new(&k).join("run.json"), &run_json).unwrap();
    std::fs::copy(&first, Path::new(&k).join(first.file_name().unwrap())).unwrap();
    go(&k, &["--resume"]);
    assert!(model(&k) == model(&a), "a run resumed after a kill differs");
    assert!(state(&k) == state(&a));
    go(&r, &["--resume"]);
    assert!(
        model(&r) == model(&a),
        "a resumed run differs from an uninterrupted one"
    );
    let info = json(&Path::new(&a).join("run.json"));
    assert_eq!(info["data"]["snapshot"], "pinned");
    assert_eq!(info["data"]["label_set"], "chest");
    assert_eq!(info["config"]["seed"], 0);
    assert!(info["data"]["versions"]["frames"].is_u64());
    assert!(
        info["code_version"]
            .as_str()
            .unwrap()
            .starts_with("mumi-training/")
    );
    assert!(info["stats"]["action"]["min"].is_array());
    assert_eq!(info["split"]["train"].as_array().unwrap().len(), 2);
    // A different seed gives different weights.
    let seeded = out("seeded");
    go(&seeded, &["--seed", "1"]);
    assert!(model(&seeded) != model(&a));

    // Rows ingested after the snapshot change nothing.
    let s2 = d.join("s2").display().to_string();
    ok(&[
        "simulate",
        "--out",
        &s2,
        "--sessions",
        "1",
        "--seed",
        "9",
        "--seconds",
        "6",
    ]);
    ok(&["ingest", "--catalog", &c, &s2]);
    let later = out("later");
    go(&later, &[]);
    assert!(
        model(&later) == model(&a),
        "new sessions changed a pinned run"
    );

    // Overfit: the loss falls and DDIM chunks come close to the labels.
    let long = config(d, "long.toml", 800);
    let fit = out("fit");
    let text = ok(&[
        "train",
        "--catalog",
        &c,
        "--snapshot",
        "pinned",
        "--labels",
        "chest",
        "--out",
        &fit,
        "--config",
        &long,
    ]);
    assert!(text.contains("offline evaluation"), "{text}");
    let info = json(&Path::new(&fit).join("run.json"));
    let epochs = info["epochs"].as_array().unwrap();
    let loss = |i: usize| epochs[i]["train_loss"].as_f64().unwrap();
    let last: f64 = (790..800).map(loss).sum::<f64>() / 10.0;
    let offline = &info["offline"];
    let l1 = offline["normalised_l1"].as_f64().unwrap();
    eprintln!(
        "overfit: loss {:.3} → {last:.4}; DDIM chunks: normalised L1 {l1:.3}, hand {:.1} mm, gripper {:.3}",
        loss(0),
        offline["hand_mm"].as_f64().unwrap(),
        offline["gripper"].as_f64().unwrap()
    );
    assert!(
        last < 0.08 && last < loss(0) / 10.0,
        "loss {} → {last}",
        loss(0)
    );
    // An untrained network scores about 0.6 here, predicting the mean action 0.24 (the
    // labels are the task segments of two fast 6 s sessions). The conditional fit comes
    // slowly: 0.45 after 400 epochs, 0.26 after 800, 0.20 after 1500 (BENCHMARKS.md).
    assert!(l1 < 0.3, "normalised L1 {l1}");

    // The ACT baseline trains through the same pipeline and evaluates the same way.
    let act_cfg = d.join("act.toml");
    std::fs::write(
        &act_cfg,
        "epochs = 3\nbatch_size = 16\nlr = 1e-3\nwarmup_steps = 5\nimage_resize = 36\nimage_crop = 32\nval_fraction = 0.0\n\
         [policy]\nmodel = \"act\"\nencoder_width = 16\n\
         [policy.act]\nd_model = 64\nheads = 4\nencoder_layers = 1\ndecoder_layers = 1\nff_dim = 128\n",
    )
    .unwrap();
    let act = out("act");
    ok(&[
        "train",
        "--catalog",
        &c,
        "--snapshot",
        "pinned",
        "--labels",
        "chest",
        "--out",
        &act,
        "--config",
        act_cfg.to_str().unwrap(),
    ]);
    let info = json(&Path::new(&act).join("run.json"));
    assert_eq!(info["config"]["policy"]["model"], "act");
    let loss = |i: usize| info["epochs"][i]["train_loss"].as_f64().unwrap();
    assert!(
        loss(2) < loss(0) / 2.0,
        "ACT loss {} → {}",
        loss(0),
        loss(2)
    );
    let e = ok(&["eval", "offline", "--run", &act, "--json"]);
    let m: serde_json::Value = serde_json::from_str(&e).unwrap();
    assert!(m["normalised_l1"].as_f64().unwrap().is_finite(), "{e}");

    // The run is readable by eval and bench.
    let e = ok(&["eval", "offline", "--run", &fit, "--json"]);
    let m: serde_json::Value = serde_json::from_str(&e).unwrap();
    assert!(
        (m["normalised_l1"].as_f64().unwrap() - l1).abs() < 1e-9,
        "{e}"
    );
    let b = ok(&["bench", "policy", "--run", &fit, "--iters", "3", "--json"]);
    let r: serde_json::Value = serde_json::from_str(&b).unwrap();
    assert!(
        r["p50_ms"].as_f64().unwrap() > 0.0 && r["iters"] == 3,
        "{b}"
    );
    // The trained run's chunks with int8 denoiser weights stay within 5 % of the normalised
    // range of f32's.
    let b = ok(&[
        "bench",
        "policy",
        "--run",
        &fit,
        "--iters",
        "2",
        "--precision",
        "int8",
        "--json",
    ]);
    let r: serde_json::Value = serde_json::from_str(&b).unwrap();
    let d = r["max_abs_diff_vs_f32"].as_f64().unwrap();
    assert!(d < 0.1, "int8 vs f32: {d}");
    // A latency budget picks the most faithful setting that fits, and refuses one nothing
    // fits.
    let b = ok(&[
        "bench",
        "policy",
        "--run",
        &fit,
        "--iters",
        "2",
        "--budget-ms",
        "100000",
        "--json",
    ]);
    let r: serde_json::Value = serde_json::from_str(&b).unwrap();
    assert_eq!(r["precision"], "f32", "{b}");
    let e = fails(&["bench", "policy", "--run", &fit, "--budget-ms", "0.000001"]);
    assert!(e.contains("--budget-ms") && e.contains("fastest"), "{e}");
    // A PyTorch reference that cannot run is named, with why.
    let e = fails(&[
        "bench",
        "policy",
        "--run",
        &fit,
        "--iters",
        "1",
        "--compare-pytorch",
        "--python",
        "/nonexistent/python3",
    ]);
    assert!(
        e.contains("PyTorch reference") && e.contains("cannot start"),
        "{e}"
    );
}
