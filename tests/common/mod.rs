//! Helpers the end-to-end tests share: running `mumi`, and the pipeline up to a pinned label
//! set.
#![allow(dead_code)] // each test binary uses its own subset

use std::path::Path;
use std::process::{Command, Output};

/// Runs `mumi` with `args`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(args)
        .output()
        .unwrap()
}

/// Runs `mumi`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    succeeded(args, run(args))
}

/// The number before `marker` in `text` (`"3 written"` → 3).
pub fn count_before(text: &str, marker: &str) -> usize {
    text.split(marker)
        .next()
        .and_then(|h| h.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count before {marker:?} in {text}"))
}

/// Asserts that `mumi args` ended in `out` successfully; returns its stdout.
pub fn succeeded(args: &[&str], out: Output) -> String {
    assert!(
        out.status.success(),
        "mumi {args:?}:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `mumi`, asserts failure, returns stderr.
pub fn fails(args: &[&str]) -> String {
    let out = run(args);
    assert!(!out.status.success(), "mumi {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Two 6 s simulated sessions (seed 4) ingested into `DIR/c`, snapshot `raw`, label set
/// `chest` from it, pinned by snapshot `pinned`. Returns the catalog path.
pub fn pinned_labels(dir: &Path) -> String {
    let s = dir.join("s").display().to_string();
    let c = dir.join("c").display().to_string();
    ok(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "2",
        "--seed",
        "4",
        "--seconds",
        "6",
    ]);
    ok(&["ingest", "--catalog", &c, &s]);
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "raw"]);
    ok(&[
        "label",
        "--catalog",
        &c,
        "--snapshot",
        "raw",
        "--name",
        "chest",
    ]);
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "pinned"]);
    c
}
