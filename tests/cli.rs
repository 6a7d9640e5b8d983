//! The command line as a user meets it (issue 13): every listing has `--json`, snapshot
//! times are human, a closed pipe ends a listing quietly, each error names its cause once,
//! and a missing ingest source is an error before anything is created.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

mod common;

use common::{fails, ok, pinned_labels};

#[test]
fn listings_errors_and_pipes_behave() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = pinned_labels(d);

    let labels: serde_json::Value =
        serde_json::from_str(&ok(&["catalog", "--catalog", &c, "labels", "--json"])).unwrap();
    assert_eq!(labels[0]["name"], "chest");
    assert_eq!(labels[0]["variant"], "chest");
    assert_eq!(labels[0]["snapshot"], "raw");
    assert_eq!(labels[0]["sessions"], 2);
    let table = ok(&["catalog", "--catalog", &c, "labels"]);
    assert!(
        table.contains("built_from") && table.contains("raw"),
        "{table}"
    );

    let snaps: serde_json::Value = serde_json::from_str(&ok(&[
        "catalog",
        "--catalog",
        &c,
        "snapshot",
        "ls",
        "--json",
    ]))
    .unwrap();
    let names: Vec<&str> = snaps
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["raw", "pinned"]);
    assert!(snaps[0]["created_utc"].as_str().unwrap().ends_with("UTC"));
    let listed = ok(&["catalog", "--catalog", &c, "snapshot", "ls"]);
    assert!(
        listed.contains(" UTC") && !listed.contains(" ms"),
        "{listed}"
    );

    // A healthy catalog has no orphan frames or label rows and no stray files to repair.
    let fsck = ok(&["catalog", "--catalog", &c, "fsck"]);
    assert!(
        fsck.contains("no orphan frames")
            && fsck.contains("no orphan label rows")
            && fsck.contains("no stray files"),
        "{fsck}"
    );
    let fsck = ok(&["catalog", "--catalog", &c, "fsck", "--repair"]);
    assert!(
        fsck.contains("no orphan frames") && fsck.contains("no orphan label rows"),
        "{fsck}"
    );
    // A file a killed writer left before its commit: reported by the dry run, which keeps
    // it, deleted by the repair, the catalog reading the same before and after.
    let stray = Path::new(&c).join("frames/part-00000-killed-c000.snappy.parquet");
    std::fs::write(&stray, [0u8; 123]).unwrap();
    let listing = ok(&["catalog", "--catalog", &c, "ls"]);
    let fsck = ok(&["catalog", "--catalog", &c, "fsck"]);
    assert!(
        fsck.contains("1 stray file(s), 123 bytes") && stray.exists(),
        "{fsck}"
    );
    let fsck = ok(&["catalog", "--catalog", &c, "fsck", "--repair"]);
    assert!(
        fsck.contains("deleted 1 stray file(s), 123 bytes") && !stray.exists(),
        "{fsck}"
    );
    assert_eq!(ok(&["catalog", "--catalog", &c, "ls"]), listing);

    // MUMI_LOG=info shows mumi's own events (a commit, naming table and version), not the
    // Delta kernel's internals.
    let logged = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(["catalog", "--catalog", &c, "snapshot", "create", "logged"])
        .env("MUMI_LOG", "info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&logged.stderr);
    assert!(logged.status.success(), "{stderr}");
    assert!(
        stderr.contains("mumi_catalog")
            && stderr.contains("committed")
            && stderr.contains("table=\"snapshots\""),
        "{stderr}"
    );
    assert!(
        !stderr.contains("deltalake") && !stderr.contains("kernel"),
        "{stderr}"
    );

    // A listing whose reader has gone (`| head` done): no panic, no backtrace.
    let mut child = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(["catalog", "--catalog", &c, "ls"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let status = child.wait().unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // Each error names its cause once.
    let e = fails(&["deploy", "sim", "--run", "/nonexistent/run"]);
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
    assert!(e.contains("/nonexistent/run"), "{e}");

    // A label set asked of a snapshot taken before it was built: named as such, with the
    // snapshots that do pin it.
    let run = d.join("run").display().to_string();
    let e = fails(&[
        "train",
        "--catalog",
        &c,
        "--snapshot",
        "raw",
        "--labels",
        "chest",
        "--out",
        &run,
    ]);
    assert!(
        e.contains("built after snapshot \"raw\"") && e.contains("pinned"),
        "{e}"
    );
    // A negative number is a value, refused for what it is.
    let e = fails(&[
        "deploy",
        "sim",
        "--catalog",
        &c,
        "--labels",
        "chest",
        "--policy",
        "replay:all",
        "--latency-ms",
        "-50",
    ]);
    assert!(
        e.contains("--latency-ms") && e.contains("-0.05") && !e.contains("unexpected argument"),
        "{e}"
    );

    // A missing source is refused before the catalog folder is created.
    let fresh = d.join("fresh");
    let e = fails(&[
        "ingest",
        "--catalog",
        &fresh.display().to_string(),
        "/nonexistent/session.mcap",
    ]);
    assert!(e.contains("/nonexistent/session.mcap"), "{e}");
    assert!(!fresh.exists());
}
