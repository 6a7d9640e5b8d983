//! A run folder: what training writes and what inference and `--resume` read.
//!
//! ```text
//! RUN/
//!   run.json             RunInfo: data source (snapshot, table versions, label set), split,
//!                        config, seed, normalisation statistics, code version, progress,
//!                        metrics
//!   model.safetensors    the EMA weights (what evaluation and deployment load)
//!   train_state.safetensors  the raw weights, the EMA, AdamW's moments: for --resume
//! ```

use std::path::{Path, PathBuf};

use mumi_labeling::Stats;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::dataset::{DataSource, Split};
use crate::error::Error;
use crate::eval::OfflineMetrics;

/// Version of the training code, stored in every run.
pub const TRAINING_VERSION: &str = concat!("mumi-training/", env!("CARGO_PKG_VERSION"));

/// `run.json`.
pub const RUN_JSON: &str = "run.json";
/// The EMA weights.
pub const MODEL_FILE: &str = "model.safetensors";
/// Raw weights, EMA and optimiser state, as runs before per-step checkpoints named it (still
/// resumed).
pub const STATE_FILE: &str = "train_state.safetensors";

/// The checkpoint after `steps` optimiser steps: raw weights, EMA and optimiser state. A
/// checkpoint is written under its own name before `run.json` names its step, and older ones
/// are removed after: the rename of `run.json` is the one commit point, so a kill at any
/// instant leaves the checkpoint `run.json` names on disk.
pub fn state_file(steps: u64) -> String {
    format!("train_state-{steps:09}.safetensors")
}

/// The files in `run` whose name `keep` picks (none if the folder cannot be read).
fn files_named(run: &Path, keep: impl Fn(&str) -> bool) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(run) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(&keep))
        .collect()
}

/// The checkpoint files in `run` other than the one of `keep_steps` (older steps, the legacy
/// name, temporaries of a killed write): what a committed epoch leaves behind.
pub(crate) fn stale_states(run: &Path, keep_steps: u64) -> Vec<PathBuf> {
    let keep = state_file(keep_steps);
    files_named(run, |n| {
        n != keep && n.starts_with("train_state") && n.contains(".safetensors")
    })
}

/// Temporary files another process left in `run` (`NAME.tmpPID`, see [`tmp_path`]): a
/// writer killed between writing and renaming. Never what `run.json` names.
pub(crate) fn stale_temporaries(run: &Path) -> Vec<PathBuf> {
    let mine = format!(".tmp{}", std::process::id());
    files_named(run, |n| {
        n.rsplit_once(".tmp")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            && !n.ends_with(&mine)
    })
}

/// How far a run got.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Epochs finished (and checkpointed).
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub steps_done: u64,
    /// Steps the whole run takes.
    pub total_steps: u64,
    /// Steps per epoch.
    pub steps_per_epoch: u64,
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epoch, from 0.
    pub epoch: usize,
    /// Mean ε-prediction loss over the epoch's steps.
    pub train_loss: f64,
    /// ε-prediction loss of the EMA weights on the validation samples (fixed noise);
    /// `None` without validation sessions.
    pub val_loss: Option<f64>,
    /// Learning rate at the epoch's last step.
    pub lr: f64,
    /// Training samples per second.
    pub samples_per_s: f64,
    /// Wall time, s.
    pub seconds: f64,
}

/// Everything `run.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The code that trained it ([`TRAINING_VERSION`]).
    pub code_version: String,
    /// The data it was trained on.
    pub data: DataSource,
    /// Sessions per split.
    pub split: Split,
    /// The settings (seed included).
    pub config: TrainConfig,
    /// Normalisation statistics (the label set's).
    pub stats: Stats,
    /// Where it trained (`cpu`, `cuda:0`).
    pub device: String,
    /// Trainable parameters.
    pub parameters: i64,
    /// Training samples per epoch.
    pub train_samples: usize,
    /// How far it got.
    pub progress: Progress,
    /// Per-epoch figures.
    pub epochs: Vec<EpochMetrics>,
    /// Offline evaluation of the final EMA weights on the validation sessions.
    pub offline: Option<OfflineMetrics>,
}

impl RunInfo {
    /// Reads `RUN/run.json`.
    pub fn read(run: &Path) -> Result<Self, Error> {
        let path = run.join(RUN_JSON);
        let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
            source,
            path: path.clone(),
        })?;
        serde_json::from_str(&text).map_err(|e| Error::Run {
            path,
            reason: e.to_string(),
        })
    }

    /// Writes `RUN/run.json` atomically.
    pub fn write(&self, run: &Path) -> Result<(), Error> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Run {
            path: run.join(RUN_JSON),
            reason: e.to_string(),
        })?;
        write_atomic(&run.join(RUN_JSON), text.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file renamed over it.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let tmp = tmp_path(path);
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })
}

/// A sibling temporary name of `path`.
pub(crate) fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only other processes' `NAME.tmpPID` files are stale (the PIDs here exceed Linux's
    /// `pid_max`, so never this process's): its own, committed files and names that merely
    /// contain `.tmp` stay.
    #[test]
    fn stale_temporaries_are_other_processes_tmp_files() {
        let dir = tempfile::tempdir().unwrap();
        let mine = tmp_path(&dir.path().join("run.json"));
        let names = [
            "model.safetensors.tmp4194305",
            "train_state-000000012.safetensors.tmp4194306",
            "model.safetensors",
            "run.json",
            "notes.tmp",
            "a.tmpfile",
        ];
        for n in names {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        std::fs::write(&mine, b"x").unwrap();
        let mut stale: Vec<String> = stale_temporaries(dir.path())
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        stale.sort();
        assert_eq!(
            stale,
            [
                "model.safetensors.tmp4194305",
                "train_state-000000012.safetensors.tmp4194306"
            ]
        );
    }
}
