//! A study's networks: the label set each needs, built from the study's snapshot and pinned
//! when missing, and the training, skipped when its run folder is finished, resumed when it
//! stopped part way.

use std::path::{Path, PathBuf};

use mumi_catalog::{At, Catalog};
use mumi_labeling::Variant;
use mumi_sim::Task;
use mumi_training::{Dataset, Event, RunInfo, TrainConfig, TrainOptions};

use crate::error::{Error, Result};

/// The label set a study builds for `task` and `variant`: `study-TASK-VARIANT`.
pub fn label_set_name(task: Task, variant: Variant) -> String {
    format!("study-{}-{}", task.name(), variant.name())
}

/// The snapshot that pins label set `label_set` built from `snapshot`: `SNAPSHOT+LABELS`.
pub fn pinned_snapshot_name(snapshot: &str, label_set: &str) -> String {
    format!("{snapshot}+{label_set}")
}

/// The label set and the snapshot that pins it, for one task and variant.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct PinnedLabels {
    /// The label set.
    pub label_set: String,
    /// The snapshot that pins it (and the study snapshot's sessions and frames).
    pub snapshot: String,
    /// Whether this call built it.
    pub built: bool,
}

/// The label set of `task` and `variant` from `snapshot`, built and pinned when missing. A
/// label set of that name built from another snapshot is refused, as is a pinning snapshot
/// that does not pin it.
pub fn ensure_labels(
    catalog: &Catalog,
    snapshot: &str,
    task: Task,
    variant: Variant,
) -> Result<PinnedLabels> {
    let label_set = label_set_name(task, variant);
    let pinned = pinned_snapshot_name(snapshot, &label_set);
    let bad = |reason: String| Error::LabelSet {
        name: label_set.clone(),
        reason,
    };
    let exists = catalog.label_sets(&At::Latest)?.contains(&label_set);
    let built = !exists;
    if exists {
        let header = catalog.label_set(&At::Latest, &label_set)?.header;
        if header.snapshot != snapshot {
            return Err(bad(format!(
                "built from snapshot {:?}, not the study's {snapshot:?}",
                header.snapshot
            )));
        }
        if header.variant != variant.name() {
            return Err(bad(format!(
                "of variant {:?}, not {}",
                header.variant,
                variant.name()
            )));
        }
    } else {
        mumi_labeling::build_label_set(catalog, snapshot, variant, &label_set, Some(task.name()))?;
    }
    let pinned_exists = catalog.snapshots()?.iter().any(|s| s.name == pinned);
    if !pinned_exists {
        catalog.create_snapshot(&pinned)?;
    }
    let at = At::Snapshot(pinned.clone());
    if !catalog.label_sets(&at)?.contains(&label_set) {
        return Err(bad(format!("snapshot {pinned:?} does not pin it")));
    }
    Ok(PinnedLabels {
        label_set,
        snapshot: pinned,
        built,
    })
}

/// Where a run folder stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// No training there yet.
    Fresh,
    /// Checkpointed part way: training resumes it.
    Partial,
    /// Trained to the end of its schedule.
    Finished,
}

/// Where the run folder `run` stands for training `cfg` on `labels`. One that holds another
/// config or other data is refused.
pub fn run_state(run: &Path, cfg: &TrainConfig, labels: &PinnedLabels) -> Result<RunState> {
    if !run.join(mumi_training::RUN_JSON).exists() {
        return Ok(RunState::Fresh);
    }
    let info = RunInfo::read(run)?;
    let bad = |reason: String| Error::Run {
        path: run.to_path_buf(),
        reason,
    };
    if info.config != *cfg {
        return Err(bad(
            "trained with another config than the study's recipe (remove it to retrain)".into(),
        ));
    }
    if info.data.label_set != labels.label_set || info.data.snapshot != labels.snapshot {
        return Err(bad(format!(
            "trained on label set {:?} of snapshot {:?}, not {:?} of {:?}",
            info.data.label_set, info.data.snapshot, labels.label_set, labels.snapshot
        )));
    }
    let p = &info.progress;
    let finished = p.epochs_done >= cfg.epochs_for(p.steps_per_epoch)
        && info.offline.is_some()
        && run.join(mumi_training::MODEL_FILE).exists();
    Ok(if finished {
        RunState::Finished
    } else {
        RunState::Partial
    })
}

/// One network to train, and where.
#[derive(Debug, Clone)]
pub struct Training<'a> {
    /// Its labels.
    pub labels: &'a PinnedLabels,
    /// Its config.
    pub cfg: &'a TrainConfig,
    /// Its run folder.
    pub run: PathBuf,
}

/// Trains `t` (resuming a partial run) unless its run folder is finished; returns its run
/// information and whether it trained now.
pub fn ensure_trained(
    catalog: &Catalog,
    t: &Training,
    device: tch::Device,
    observe: &mut dyn FnMut(&Event),
) -> Result<(RunInfo, bool)> {
    let state = run_state(&t.run, t.cfg, t.labels)?;
    if state == RunState::Finished {
        return Ok((RunInfo::read(&t.run)?, false));
    }
    let cache = catalog.local_cache_dir().join("images");
    let data = Dataset::load(
        catalog,
        &t.labels.snapshot,
        &t.labels.label_set,
        t.cfg.image_resize,
        t.cfg.policy.horizon as usize,
        &cache,
        &|_, _| {},
    )?;
    let opts = TrainOptions {
        device,
        resume: state == RunState::Partial,
        ..TrainOptions::default()
    };
    let info = mumi_training::train(&data, t.cfg, &t.run, &opts, observe)?;
    Ok((info, true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_tasks_and_variants() {
        let l = label_set_name(Task::BookPlacement, Variant::Global);
        assert_eq!(l, "study-book_placement-global");
        assert_eq!(
            pinned_snapshot_name("v1", &l),
            "v1+study-book_placement-global"
        );
    }

    #[test]
    fn an_empty_run_folder_is_fresh() {
        let d = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let labels = PinnedLabels {
            label_set: "l".into(),
            snapshot: "s".into(),
            built: false,
        };
        let cfg = TrainConfig::default();
        assert_eq!(
            run_state(d.path(), &cfg, &labels).ok(),
            Some(RunState::Fresh)
        );
    }
}
