//! End-to-end: `mumi simulate` through the binary.

use std::process::Command;

fn mumi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mumi"))
}

/// `mumi simulate --out DIR ARGS…`, its output.
fn simulate(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    mumi()
        .args(["simulate", "--out"])
        .arg(dir)
        .args(args)
        .output()
        .unwrap()
}

/// `mumi simulate` of short, small sessions (3 s at 320 × 200) with `args` besides; it
/// must succeed. Its standard output.
fn simulate_small(dir: &std::path::Path, args: &[&str]) -> String {
    let small = ["--seconds", "3", "--width", "320", "--height", "200"];
    let out = simulate(dir, &[&small[..], args].concat());
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn simulate_writes_sessions_and_truth() {
    let dir = tempfile::tempdir().unwrap();
    let stdout = simulate_small(dir.path(), &["--sessions", "2", "--seed", "5"]);
    assert!(stdout.contains("wrote 2 session(s)"), "{stdout}");
    // Without --task the sessions cycle through the tasks.
    for name in [
        "sim-s5-000-tea_bag_placement",
        "sim-s5-001-turn_off_the_light",
    ] {
        for ext in ["mcap", "truth.csv", "truth.json"] {
            let path = dir.path().join(format!("{name}.{ext}"));
            assert!(path.is_file(), "{path:?}");
        }
        assert!(stdout.contains(name), "{stdout}");
    }
    let rec = mumi_session::read_recording(
        &dir.path().join("sim-s5-000-tea_bag_placement.mcap"),
        &Default::default(),
    )
    .unwrap();
    assert!(rec.problems.is_empty(), "{:?}", rec.problems);
    let k = rec.chest.intrinsics.unwrap();
    assert_eq!((k.width, k.height), (320, 200));
    assert!((k.fx - 190.0).abs() < 1e-9);
    // Without --hand-fov-deg the hand camera has the chest camera's lens.
    assert_eq!(rec.hand.intrinsics.unwrap().fx, k.fx);
    // 3 s at 30 Hz.
    assert!(
        (rec.chest.images.len() as i64 - 90).abs() <= 1,
        "{}",
        rec.chest.images.len()
    );
}

/// A wide hand camera (`--hand-fov-deg`) is written into the hand's `CameraInfo`, where
/// ingest reads it; the chest camera keeps its lens.
#[test]
fn a_wide_hand_camera_is_recorded_in_its_camera_info() {
    let dir = tempfile::tempdir().unwrap();
    simulate_small(
        dir.path(),
        &["--task", "tea_bag_placement", "--hand-fov-deg", "120"],
    );
    let rec = mumi_session::read_recording(
        &dir.path().join("sim-s0-000-tea_bag_placement.mcap"),
        &Default::default(),
    )
    .unwrap();
    let (chest, hand) = (rec.chest.intrinsics.unwrap(), rec.hand.intrinsics.unwrap());
    assert!((chest.fx - 190.0).abs() < 1e-9);
    // 160 px either side of the centre at 60° off the axis.
    let half_fov_deg = (hand.cx / hand.fx).atan().to_degrees();
    assert!((half_fov_deg - 60.0).abs() < 1e-6, "{half_fov_deg}");
}

#[test]
fn simulate_faults_by_name() {
    let dir = tempfile::tempdir().unwrap();
    simulate_small(
        dir.path(),
        &["--task", "book_placement", "--fault", "time-jump"],
    );
    assert!(
        dir.path()
            .join("sim-s0-000-book_placement-time-jump.mcap")
            .is_file()
    );
}

#[test]
fn bad_arguments_are_named() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["--task", "juggling"], "juggling"),
        (vec!["--fault", "meteor"], "meteor"),
        (vec!["--sessions", "0"], "--sessions"),
        (vec!["--seconds", "0.5"], "--seconds"),
        (vec!["--aim-imprecision-m", "0.5"], "--aim-imprecision-m"),
        (
            vec!["--place-aim-imprecision-m", "0.3"],
            "--place-aim-imprecision-m",
        ),
        (
            vec!["--aim-height-imprecision-m", "0.06"],
            "--aim-height-imprecision-m",
        ),
        (
            vec!["--turn-imprecision-deg", "90"],
            "--turn-imprecision-deg",
        ),
        (vec!["--carry-timing-jitter", "1"], "--carry-timing-jitter"),
        (
            vec!["--table-b-walk-imprecision-m", "0.3"],
            "--table-b-walk-imprecision-m",
        ),
        (
            vec!["--table-b-heading-imprecision-deg", "NaN"],
            "--table-b-heading-imprecision-deg",
        ),
        (
            vec!["--table-b-side-imprecision-m", "0.5"],
            "--table-b-side-imprecision-m",
        ),
        (vec!["--hand-fov-deg", "170"], "--hand-fov-deg"),
    ] {
        let out = simulate(dir.path(), &args);
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
