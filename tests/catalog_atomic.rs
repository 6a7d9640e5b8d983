//! Catalog writes with real processes: `kill -9` in the middle of an ingest leaves every
//! table readable at a consistent version, two ingests into one root at once both land, and
//! the same sessions ingested (or one label set built) by several processes at once land
//! once.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mumi_catalog::{At, Catalog};

fn mumi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mumi"))
}

fn simulate(out: &Path, sessions: usize, seed: u64) {
    let st = mumi()
        .args(["simulate", "--out"])
        .arg(out)
        .args([
            "--sessions",
            &sessions.to_string(),
            "--seed",
            &seed.to_string(),
            "--seconds",
            "5",
            "--width",
            "320",
            "--height",
            "200",
        ])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
}

/// Every visible session has exactly its frames: nothing half-written shows.
fn assert_consistent(root: &Path) -> usize {
    let cat = Catalog::open(root).unwrap();
    let sessions = cat.sessions(&At::Latest).unwrap();
    let frames = cat.frames(&At::Latest, None, false).unwrap();
    let mut expected = 0i64;
    if sessions.height() > 0 {
        expected = sessions
            .column("n_frames")
            .unwrap()
            .i64()
            .unwrap()
            .iter()
            .flatten()
            .sum();
    }
    assert_eq!(
        frames.height() as i64,
        expected,
        "frames visible vs sessions' n_frames"
    );
    sessions.height()
}

#[test]
fn kill_9_mid_ingest_leaves_tables_readable_and_a_rerun_completes() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    simulate(&sessions, 12, 21);
    let root = dir.path().join("catalog");
    // Kill at several moments: before any commit, between commits, after some batches.
    for delay_ms in [300, 1200, 2500] {
        let mut child = mumi()
            .args(["ingest", "--catalog"])
            .arg(&root)
            .arg(&sessions)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        assert_consistent(&root);
    }
    let st = mumi()
        .args(["ingest", "--catalog"])
        .arg(&root)
        .arg(&sessions)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(assert_consistent(&root), 12);
    // And once more: nothing new.
    let st = mumi()
        .args(["ingest", "--catalog"])
        .arg(&root)
        .arg(&sessions)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(assert_consistent(&root), 12);
}

#[test]
fn two_ingests_at_once_both_land() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    simulate(&a, 4, 31);
    simulate(&b, 4, 32);
    let root = dir.path().join("catalog");
    let started = Instant::now();
    let spawn = |src: &Path| {
        mumi()
            .args(["ingest", "--catalog"])
            .arg(&root)
            .arg(src)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (ca, cb) = (spawn(&a), spawn(&b));
    let (oa, ob) = (
        ca.wait_with_output().unwrap(),
        cb.wait_with_output().unwrap(),
    );
    assert!(
        oa.status.success(),
        "{}",
        String::from_utf8_lossy(&oa.stderr)
    );
    assert!(
        ob.status.success(),
        "{}",
        String::from_utf8_lossy(&ob.stderr)
    );
    assert_eq!(assert_consistent(&root), 8, "after {:?}", started.elapsed());
}

fn wait_all(children: Vec<std::process::Child>) -> Vec<std::process::Output> {
    children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect()
}

#[test]
fn one_source_ingested_by_three_processes_at_once_lands_once() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("s");
    simulate(&src, 3, 33);
    let root = dir.path().join("catalog");
    let spawn = || {
        mumi()
            .args(["ingest", "--catalog"])
            .arg(&root)
            .arg(&src)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let outs = wait_all(vec![spawn(), spawn(), spawn()]);
    let mut written = 0;
    for o in &outs {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout);
        let n: usize = text
            .split(" written")
            .next()
            .and_then(|h| h.rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no written count in {text}"));
        written += n;
    }
    assert_eq!(
        written, 3,
        "the three ingests together wrote each session once"
    );
    assert_eq!(assert_consistent(&root), 3);
    // As many commits as one ingest alone makes: no process wrote a session again.
    let alone = dir.path().join("alone");
    let st = mumi()
        .args(["ingest", "--catalog"])
        .arg(&alone)
        .arg(&src)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    // (The labels table is left out: three processes creating the tables at once may add a
    // commit to it; no rows either way.)
    let versions = |r: &Path| {
        let v = Catalog::open(r).unwrap().versions().unwrap();
        (v.sessions, v.frames)
    };
    assert_eq!(versions(&root), versions(&alone));
}

#[test]
fn one_label_set_built_by_three_processes_at_once_is_built_once() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("s");
    simulate(&src, 2, 34);
    let root = dir.path().join("catalog");
    let c = root.display().to_string();
    let st = mumi()
        .args(["ingest", "--catalog", &c])
        .arg(&src)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let st = mumi()
        .args(["catalog", "--catalog", &c, "snapshot", "create", "v1"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let spawn = || {
        mumi()
            .args([
                "label",
                "--catalog",
                &c,
                "--snapshot",
                "v1",
                "--name",
                "chest",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let outs = wait_all(vec![spawn(), spawn(), spawn()]);
    let ok = outs.iter().filter(|o| o.status.success()).count();
    assert_eq!(ok, 1, "exactly one build lands");
    for o in outs.iter().filter(|o| !o.status.success()) {
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("chest") && e.contains("exists"), "{e}");
    }
    let cat = Catalog::open(&root).unwrap();
    let set = cat.label_set(&At::Latest, "chest").unwrap();
    let mut keys: Vec<(String, i32)> = set
        .rows
        .iter()
        .map(|r| (r.session_id.clone(), r.frame_index))
        .collect();
    let n = keys.len();
    keys.sort();
    keys.dedup();
    assert_eq!(
        keys.len(),
        n,
        "each frame labelled once, not once per build"
    );
    assert_eq!(cat.versions().unwrap().labels, Some(1));
}
