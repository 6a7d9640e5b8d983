//! Catalog writes with real processes: `kill -9` at any instant of an ingest leaves every
//! table readable at a consistent version and a retry lands once, leaving nothing behind, two ingests into one root at once both land, and
//! the same sessions ingested (or one label set built) by several processes at once land
//! once, and shard workers (`--shard I/N`) split one set of sources between them.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use mumi_catalog::{At, Catalog};

mod common;

use common::count_before;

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

/// Runs `cmd`, which must succeed; its stdout.
fn ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn ingest(root: &Path, src: &Path) -> String {
    ok(mumi().args(["ingest", "--catalog"]).arg(root).arg(src))
}

/// `kill -9` at ten evenly spaced instants of an ingest (from before the first commit to
/// after the last; whatever falls between two commits or mid-file): each time every table
/// reads at a consistent version, and a retry lands every session exactly once and leaves
/// nothing an outside Delta reader sees beyond mumi's view (no orphan frames, no stray
/// files).
#[test]
fn kill_9_at_ten_instants_of_an_ingest_then_a_retry_lands_once_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    simulate(&sessions, 4, 21);
    let alone = dir.path().join("alone");
    let started = Instant::now();
    ingest(&alone, &sessions);
    let whole = started.elapsed();
    assert_eq!(assert_consistent(&alone), 4);
    let frames = |root: &Path| {
        Catalog::open(root)
            .unwrap()
            .frames(&At::Latest, None, false)
            .unwrap()
            .height()
    };
    let expected = frames(&alone);
    let mut recovered = 0;
    for k in 1..=10u32 {
        let root = dir.path().join(format!("killed-{k}"));
        let mut child = mumi()
            .args(["ingest", "--catalog"])
            .arg(&root)
            .arg(&sessions)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole * k / 11);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        if root.join("sessions").join("_delta_log").is_dir() {
            assert!(assert_consistent(&root) <= 4, "instant {k}");
        }
        let out = ingest(&root, &sessions);
        recovered += usize::from(out.contains("recovered:"));
        assert_eq!(assert_consistent(&root), 4, "instant {k}: {out}");
        assert_eq!(frames(&root), expected, "instant {k}");
        let cat = Catalog::open(&root).unwrap();
        assert_eq!(cat.orphan_frames().unwrap(), vec![], "instant {k}");
        assert_eq!(cat.stray_files().unwrap(), vec![], "instant {k}");
        // And once more: nothing new.
        let again = ingest(&root, &sessions);
        assert!(again.contains("0 written"), "instant {k}: {again}");
    }
    eprintln!("{recovered} of 10 retries cleared a dead writer's leftovers");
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
        written += count_before(&String::from_utf8_lossy(&o.stdout), " written");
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
    // Every table, the labels' too: three processes creating the tables at once create
    // each once.
    let versions = |r: &Path| {
        let v = Catalog::open(r).unwrap().versions().unwrap();
        (v.sessions, v.frames, v.labels, v.label_sets)
    };
    assert_eq!(versions(&root), versions(&alone));
}

/// `ingest --shard I/4` by four workers at once on the same sources: between them every
/// session once (the same sessions as one unsharded ingest), each worker reporting the rest
/// as other shards'; a worker rerun writes nothing; a spec outside 0 ≤ I < N is refused.
#[test]
fn four_shard_workers_at_once_ingest_every_session_once() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("s");
    simulate(&src, 6, 35);
    let root = dir.path().join("catalog");
    let spawn = |i: usize| {
        mumi()
            .args(["ingest", "--catalog"])
            .arg(&root)
            .args(["--shard", &format!("{i}/4")])
            .arg(&src)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let outs = wait_all((0..4).map(spawn).collect());
    let (mut written, mut others) = (0, 0);
    for o in &outs {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout);
        written += count_before(&text, " written");
        others += if text.contains("left to the other shards") {
            count_before(&text, " session(s) left")
        } else {
            0
        };
    }
    assert_eq!(
        written, 6,
        "the four workers together wrote each session once"
    );
    assert_eq!(others, 3 * 6, "each worker left the others' sessions");
    assert_eq!(assert_consistent(&root), 6);
    let alone = dir.path().join("alone");
    ingest(&alone, &src);
    let ids = |r: &Path| {
        let mut v: Vec<String> = Catalog::open(r)
            .unwrap()
            .session_ids(&At::Latest)
            .unwrap()
            .into_iter()
            .collect();
        v.sort();
        v
    };
    assert_eq!(ids(&root), ids(&alone));
    let again = ok(mumi()
        .args(["ingest", "--catalog"])
        .arg(&root)
        .args(["--shard", "0/4"])
        .arg(&src));
    assert!(again.contains("0 written"), "{again}");
    let bad = mumi()
        .args(["ingest", "--catalog"])
        .arg(&root)
        .args(["--shard", "4/4"])
        .arg(&src)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(e.contains("\"4/4\"") && e.contains("0 <= I < N"), "{e}");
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

/// `mumi label` on `root`'s snapshot `v1` as set `name`; its stdout.
fn label(root: &Path, name: &str) -> String {
    ok(&mut label_command(root, name))
}

/// The `mumi label` command of [`label`], not yet run.
fn label_command(root: &Path, name: &str) -> Command {
    let mut cmd = mumi();
    cmd.args(["label", "--catalog"]).arg(root).args([
        "--snapshot",
        "v1",
        "--frame",
        "chest",
        "--name",
        name,
    ]);
    cmd
}

/// `kill -9` at ten instants of a label build: the set is either whole or absent, and a
/// retry builds it once, leaving no rows an outside reader sees beyond mumi's view (no
/// orphan label rows, no stray files).
#[test]
fn kill_9_at_ten_instants_of_a_label_build_then_a_retry_lands_once() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    simulate(&sessions, 3, 23);
    let base = dir.path().join("base");
    ingest(&base, &sessions);
    Catalog::open(&base).unwrap().create_snapshot("v1").unwrap();
    let copy = |to: &Path| {
        let st = Command::new("cp")
            .arg("-r")
            .arg(&base)
            .arg(to)
            .status()
            .unwrap();
        assert!(st.success());
    };
    let alone = dir.path().join("alone");
    copy(&alone);
    let started = Instant::now();
    label(&alone, "chest");
    let whole = started.elapsed();
    let rows = |root: &Path| {
        let cat = Catalog::open(root).unwrap();
        cat.label_sets(&At::Latest)
            .unwrap()
            .contains(&"chest".to_string())
            .then(|| cat.labels(&At::Latest, "chest").unwrap().height())
    };
    let expected = rows(&alone).expect("built");
    for k in 1..=10u32 {
        let root = dir.path().join(format!("killed-{k}"));
        copy(&root);
        let mut child = label_command(&root, "chest")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole * k / 11);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        match rows(&root) {
            Some(n) => assert_eq!(n, expected, "instant {k}: a set shows whole"),
            None => {
                label(&root, "chest");
            }
        }
        assert_eq!(rows(&root), Some(expected), "instant {k}");
        let cat = Catalog::open(&root).unwrap();
        assert_eq!(cat.orphan_labels().unwrap(), vec![], "instant {k}");
        assert_eq!(cat.stray_files().unwrap(), vec![], "instant {k}");
    }
}

/// `mumi bench ingest` with 1 and then 3 workers: each worker count a fresh catalog holding
/// every session once, the counts summed from the workers' `--summary-json`, no commit
/// retried (the sessions writer lock serializes them).
#[test]
fn bench_ingest_measures_each_worker_count_on_a_fresh_catalog() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("s");
    simulate(&src, 4, 36);
    let base = dir.path().join("bench");
    let out = ok(mumi()
        .args(["bench", "ingest", "--json", "--workers", "1,3", "--catalog"])
        .arg(&base)
        .arg(&src));
    let rows: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2, "{out}");
    for (row, workers) in rows.iter().zip([1, 3]) {
        assert_eq!(row["workers"], workers, "{row}");
        assert_eq!(row["sessions"], 4, "{row}");
        assert_eq!(row["commits"]["retries"], 0, "{row}");
        // Each worker that wrote made a frames and a sessions commit per batch.
        let commits = row["commits"]["commits"].as_u64().unwrap();
        assert!((2..=2 * workers).contains(&commits), "{row}");
        assert!(row["wall_s"].as_f64().unwrap() > 0.0, "{row}");
        let root = PathBuf::from(row["catalog"].as_str().unwrap());
        assert!(root.starts_with(&base), "{row}");
        assert_eq!(assert_consistent(&root), 4);
    }
    let e = String::from_utf8_lossy(
        &mumi()
            .args(["bench", "ingest", "--workers", "0", "--catalog"])
            .arg(&base)
            .arg(&src)
            .output()
            .unwrap()
            .stderr,
    )
    .into_owned();
    assert!(e.contains("--workers must list positive counts"), "{e}");
}
