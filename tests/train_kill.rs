//! `kill -9` at ten evenly spaced instants of a training run — loading the data, inside an
//! epoch, between a checkpoint and the `run.json` that commits it, during the final
//! evaluation — then the same command with `--resume`: each run finishes bit-identical to the
//! uninterrupted one and its folder holds what that one's holds (one checkpoint, no
//! temporary file). Its own test binary: two libtorch processes at once starve each other on
//! two cores, and test binaries run one at a time.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

mod common;

use common::{ok, pinned_labels};

/// The tiny preset at 32² images, four epochs of the two sessions (a checkpoint each).
fn config(dir: &Path) -> String {
    let p = dir.join("four.toml");
    std::fs::write(
        &p,
        "epochs = 4\nbatch_size = 32\nlr = 2e-3\nwarmup_steps = 20\n\
         image_resize = 36\nimage_crop = 32\nval_fraction = 0.0\n\
         [policy]\nencoder_width = 16\n\
         [policy.unet]\ndown_dims = [32, 64]\nkernel = 3\nstep_embed_dim = 32\n",
    )
    .unwrap();
    p.display().to_string()
}

fn names(run: &Path) -> BTreeSet<String> {
    std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn kill_9_at_ten_instants_of_training_then_resume_is_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = pinned_labels(d);
    let cfg = config(d);
    let args = |run: &Path, resume: bool| {
        let mut v: Vec<String> = [
            "train",
            "--catalog",
            &c,
            "--snapshot",
            "pinned",
            "--labels",
            "chest",
            "--config",
            &cfg,
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.push(run.display().to_string());
        if resume {
            v.push("--resume".into());
        }
        v
    };
    let go = |run: &Path, resume: bool| {
        let a = args(run, resume);
        ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    };
    let model = |run: &Path| std::fs::read(run.join("model.safetensors")).unwrap();

    let whole = d.join("whole");
    let started = Instant::now();
    go(&whole, false);
    let length = started.elapsed();
    let files = names(&whole);
    assert_eq!(
        files
            .iter()
            .filter(|n| n.starts_with("train_state"))
            .count(),
        1,
        "{files:?}"
    );
    for k in 1..=10u32 {
        let run = d.join(format!("killed-{k}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_mumi"))
            .args(args(&run, false))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(length * k / 11);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        go(&run, true);
        assert!(
            model(&run) == model(&whole),
            "instant {k}/11 of {length:?}: the resumed run's weights differ"
        );
        let state = |r: &Path| {
            let n = names(r)
                .into_iter()
                .find(|n| n.starts_with("train_state"))
                .unwrap();
            std::fs::read(r.join(n)).unwrap()
        };
        assert!(
            state(&run) == state(&whole),
            "instant {k}: checkpoints differ"
        );
        assert_eq!(names(&run), files, "instant {k}: what the folder holds");
    }
}
