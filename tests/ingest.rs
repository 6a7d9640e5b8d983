//! End-to-end through the CLI: simulated sessions of all four tasks and of every fault, plus
//! the shared fixtures, ingested in one run; the good ones land accepted, each fault is
//! rejected with its reason, re-ingesting adds nothing; browse and snapshot the catalog.

use std::path::Path;
use std::process::{Command, Output};

fn mumi(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "mumi {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fixtures() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .display()
        .to_string()
}

#[test]
fn ingest_sim_tasks_faults_and_fixtures_then_browse() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    let s = sessions.display().to_string();
    mumi(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "4",
        "--seconds",
        "12",
        "--seed",
        "11",
    ]);
    for fault in [
        "vio-diverged",
        "no-board",
        "truncated",
        "time-jump",
        "dropped-frames",
        "damaged-chunk",
    ] {
        mumi(&[
            "simulate",
            "--out",
            &s,
            "--task",
            "tea_bag_placement",
            "--seconds",
            "12",
            "--seed",
            "12",
            "--fault",
            fault,
        ]);
    }
    let catalog = dir.path().join("catalog").display().to_string();
    let rrd = dir.path().join("ingest.rrd");
    let out = stdout(&mumi(&[
        "ingest",
        "--catalog",
        &catalog,
        "--rrd",
        &rrd.display().to_string(),
        &s,
        &fixtures(),
    ]));
    let rrd_bytes = std::fs::read(&rrd).unwrap();
    assert!(
        rrd_bytes.starts_with(b"RRF2") && rrd_bytes.len() > 100_000,
        "{} bytes of rrd",
        rrd_bytes.len()
    );
    assert!(
        out.contains("12 session(s) found, 12 written (6 accepted, 6 rejected)"),
        "{out}"
    );
    for (fault, reason) in [
        ("vio-diverged", "vio_sigma_max_mm_hand="),
        ("no-board", "board_detections_chest=0<"),
        ("truncated", "truncated"),
        ("time-jump", "stamp_jump_ms_hand="),
        ("dropped-frames", "dropped_frames_pct_"),
        ("damaged-chunk", "-damaged-chunk.mcap#"),
    ] {
        let line = out
            .lines()
            .find(|l| l.contains(&format!("-{fault}.mcap")))
            .unwrap_or_else(|| panic!("{fault}: {out}"));
        assert!(
            line.starts_with("rejected") && line.contains(reason),
            "{fault}: {line}"
        );
    }
    for task in [
        "tea_bag_placement",
        "turn_off_the_light",
        "book_placement",
        "household_manipulation",
    ] {
        let line = out
            .lines()
            .find(|l| l.contains("sim-s11-") && l.contains(task))
            .unwrap_or_else(|| panic!("{task}: {out}"));
        assert!(line.starts_with("accepted"), "{line}");
    }

    // The catalog's chest-relative hand poses of the four task sessions against their truth.
    let cat = mumi_catalog::Catalog::open(Path::new(&catalog)).unwrap();
    for task in [
        "tea_bag_placement",
        "turn_off_the_light",
        "book_placement",
        "household_manipulation",
    ] {
        let stem = sessions.join(format!(
            "sim-s11-{:03}-{task}",
            [
                "tea_bag_placement",
                "turn_off_the_light",
                "book_placement",
                "household_manipulation"
            ]
            .iter()
            .position(|t| *t == task)
            .unwrap()
        ));
        let (mm, deg) = rel_error_against_truth(&cat, &stem);
        assert!(mm <= 5.0 && deg <= 0.5, "{task}: {mm:.2} mm, {deg:.3}°");
    }

    // The same sources again add nothing.
    let again = stdout(&mumi(&["ingest", "--catalog", &catalog, &s, &fixtures()]));
    assert!(
        again.contains("12 session(s) found, 0 written (0 accepted, 0 rejected), 12 skipped"),
        "{again}"
    );

    // Browse: JSON for machines.
    let ls: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "ls",
        "--json",
    ])))
    .unwrap();
    assert_eq!(ls.as_array().unwrap().len(), 12);
    let rejected: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "ls",
        "--rejected",
        "--json",
    ])))
    .unwrap();
    assert_eq!(rejected.as_array().unwrap().len(), 6);
    assert!(
        rejected
            .as_array()
            .unwrap()
            .iter()
            .all(|r| !r["reject_reasons"].as_array().unwrap().is_empty())
    );
    let light: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "ls",
        "--accepted",
        "--task",
        "turn_off_the_light",
        "--json",
    ])))
    .unwrap();
    assert_eq!(light.as_array().unwrap().len(), 1);
    let id = light[0]["session_id"].as_str().unwrap();
    let show: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "show",
        &id[..8],
        "--json",
    ])))
    .unwrap();
    assert_eq!(show["session"]["task"], "turn_off_the_light");
    assert_eq!(show["session"]["accepted"], true);
    assert!(show["frames"]["frames"].as_u64().unwrap() >= 100);
    assert!(show["session"]["anchor_rms_mm_hand"].as_f64().unwrap() < 10.0);

    // Snapshots: create, refuse the same name, list; a later ingest leaves the snapshot as it was.
    mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "snapshot",
        "create",
        "first",
    ]);
    let dup = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args([
            "catalog",
            "--catalog",
            &catalog,
            "snapshot",
            "create",
            "first",
        ])
        .output()
        .unwrap();
    assert!(!dup.status.success());
    assert!(String::from_utf8_lossy(&dup.stderr).contains("\"first\" exists"));
    let more = dir.path().join("more").display().to_string();
    mumi(&["simulate", "--out", &more, "--seconds", "6", "--seed", "13"]);
    mumi(&["ingest", "--catalog", &catalog, &more]);
    let now: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "ls",
        "--json",
    ])))
    .unwrap();
    let then: serde_json::Value = serde_json::from_str(&stdout(&mumi(&[
        "catalog",
        "--catalog",
        &catalog,
        "ls",
        "--snapshot",
        "first",
        "--json",
    ])))
    .unwrap();
    assert_eq!(now.as_array().unwrap().len(), 13);
    assert_eq!(then.as_array().unwrap().len(), 12);
    let listed = stdout(&mumi(&["catalog", "--catalog", &catalog, "snapshot", "ls"]));
    let rows: Vec<&str> = listed.lines().skip(1).collect();
    assert!(rows.len() == 1 && rows[0].starts_with("first "), "{listed}");
}

/// RMS position (mm) and rotation (deg) error of a session's `rel_*` in the catalog against
/// its `.truth.csv`, by stamp.
fn rel_error_against_truth(cat: &mumi_catalog::Catalog, stem: &Path) -> (f64, f64) {
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    let source = stem.with_extension("mcap").display().to_string();
    let sessions = cat.sessions(&mumi_catalog::At::Latest).unwrap();
    let ids = sessions
        .column("session_id")
        .unwrap()
        .str()
        .unwrap()
        .clone();
    let sources = sessions.column("source").unwrap().str().unwrap().clone();
    let id = ids
        .iter()
        .zip(sources.iter())
        .find(|(_, s)| *s == Some(source.as_str()))
        .and_then(|(i, _)| i)
        .unwrap()
        .to_owned();
    let frames = cat
        .frames(&mumi_catalog::At::Latest, Some(&id), false)
        .unwrap();
    let col = |n: &str| {
        frames
            .column(n)
            .unwrap()
            .f64()
            .unwrap()
            .iter()
            .map(|v| v.unwrap())
            .collect::<Vec<f64>>()
    };
    let t: Vec<i64> = frames
        .column("t_ns")
        .unwrap()
        .i64()
        .unwrap()
        .iter()
        .map(|v| v.unwrap())
        .collect();
    let (x, y, z, qw, qx, qy, qz) = (
        col("rel_x"),
        col("rel_y"),
        col("rel_z"),
        col("rel_qw"),
        col("rel_qx"),
        col("rel_qy"),
        col("rel_qz"),
    );
    let truth: std::collections::HashMap<i64, Vec<f64>> =
        std::fs::read_to_string(stem.with_extension("truth.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                (
                    v[0].parse().unwrap(),
                    v[15..22].iter().map(|x| x.parse().unwrap()).collect(),
                )
            })
            .collect();
    let (mut st, mut sr) = (0.0, 0.0);
    for i in 0..t.len() {
        let r = &truth[&t[i]];
        st += (Vector3::new(x[i], y[i], z[i]) - Vector3::new(r[0], r[1], r[2])).norm_squared();
        let q = UnitQuaternion::from_quaternion(Quaternion::new(qw[i], qx[i], qy[i], qz[i]));
        let qt = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[4], r[5], r[6]));
        sr += q.angle_to(&qt).powi(2);
    }
    let n = t.len() as f64;
    ((st / n).sqrt() * 1e3, (sr / n).sqrt().to_degrees())
}

#[test]
fn not_a_session_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("x.txt");
    std::fs::write(&bogus, "hello").unwrap();
    let catalog = dir.path().join("catalog").display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(["ingest", "--catalog", &catalog])
        .arg(&bogus)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("x.txt"), "{err}");
}

#[test]
fn browsing_a_missing_catalog_is_an_error_not_a_new_catalog() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("typo");
    let out = Command::new(env!("CARGO_BIN_EXE_mumi"))
        .args(["catalog", "--catalog"])
        .arg(&root)
        .arg("ls")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no catalog at"));
    assert!(!root.exists());
}
