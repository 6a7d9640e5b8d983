//! The paper's comparison study (Table I, §V-B) run on the simulated robot from one catalog
//! snapshot.
//!
//! ## Concepts
//!
//! ### Rows
//! A [`Row`] is a policy class (the cross-view diffusion policy or the ACT baseline) × an
//! action label (chest-relative or global, [`mumi_labeling::Variant`]) × an execution
//! ([`mumi_deploy::Matching`]): the four baselines execute time-indexed chunks as the
//! original stacks do, Mobile UMI splices by state matching, and the two ablations change one
//! thing each from it. [`Row::definition`] says what each is where the paper leaves a choice.
//!
//! ### Networks
//! Rows that share a [`Network`] (policy class × label) share its training: one network per
//! task, trained with one [`Recipe`] on the label set the study builds and pins itself
//! (`study-TASK-VARIANT`, pinned by snapshot `SNAPSHOT+study-TASK-VARIANT`). A run folder is
//! ordinary `mumi train` output: `mumi eval offline` and `mumi deploy sim` read it.
//!
//! ### Trials
//! Trial `i` of every row on a task has seed `seed + i`: the same scene draw, start and
//! actuation noise for every row, and the policy's noise reseeded from it. Trials run in
//! parallel over the cores, one libtorch thread each, so a trial's outcome does not depend
//! on how many run at once; each is appended to its cell's log as it ends.
//!
//! ### Folder
//! `OUT/plan.json` (what the study is), `OUT/runs/TASK/NETWORK/`, `OUT/trials/TASK/ROW.jsonl`,
//! `OUT/recordings/TASK/ROW.rrd` (the first trial of each cell), and the outcome:
//! `study.json` (every trial; no wall-clock time, so the same snapshot and seed give the same
//! file), `study.md`, `study.html`. `--resume` continues a study: finished trainings and
//! trials are skipped, a training stopped part way resumes from its checkpoint.
#![warn(missing_docs)]

mod config;
mod error;
mod prepare;
mod render;
mod rows;
mod table;
mod trials;

use std::path::{Path, PathBuf};
use std::time::Instant;

use mumi_catalog::Catalog;
use mumi_deploy::{RobotConfig, SimEpisodes};
use mumi_sim::Task;
use serde::{Deserialize, Serialize};

pub use crate::{
    config::{Recipe, SIM_STEPS, StudyConfig, TaskRecipe},
    error::{Error, Result},
    prepare::{
        PinnedLabels, RunState, Training, ensure_labels, ensure_trained, label_set_name,
        pinned_snapshot_name, run_state,
    },
    render::{Timing, chart_svg, html, markdown},
    rows::{Network, PaperRow, PolicyClass, Row},
    table::{
        CellSummary, NetworkRecord, RowDefinition, STUDY_VERSION, StudyReport, TableRow,
        TaskRecipeRecord, networks_of, task_title,
    },
    trials::{Cell, TrialRecord, TrialSettings, read_log, run_cell},
};

/// How a study runs (none of it changes its outcome).
#[derive(Debug, Clone)]
pub struct StudyOptions {
    /// Continue the study in the folder.
    pub resume: bool,
    /// Where the networks train and run.
    pub device: tch::Device,
    /// Trials at once (0: one per core).
    pub jobs: usize,
    /// Write a Rerun recording of each cell's first trial.
    pub record: bool,
}

/// What a study reports as it goes.
#[derive(Debug)]
pub enum StudyEvent<'a> {
    /// A label set is ready.
    Labels(&'a PinnedLabels),
    /// A network's training starts (`state`: fresh or resumed) or is found finished.
    Network {
        /// Its task.
        task: Task,
        /// Which.
        network: Network,
        /// Where its run folder stood.
        state: RunState,
    },
    /// A training step or epoch.
    Train(&'a mumi_training::Event),
    /// A cell's trials start: `done` of `trials` were in its log.
    Cell {
        /// The task.
        task: Task,
        /// The row.
        row: Row,
        /// Trials in the cell.
        trials: usize,
        /// Of those, already finished.
        done: usize,
    },
    /// A trial finished.
    Trial(&'a TrialRecord),
}

/// What `plan.json` pins: a resumed study must be the same study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Plan {
    catalog: PathBuf,
    snapshot: String,
    settings: StudyConfig,
}

/// Where a study's files go.
#[derive(Debug, Clone)]
struct Folder(PathBuf);

impl Folder {
    fn plan(&self) -> PathBuf {
        self.0.join("plan.json")
    }
    fn run(&self, task: Task, network: Network) -> PathBuf {
        self.0.join("runs").join(task.name()).join(network.name())
    }
    fn log(&self, task: Task, row: Row) -> PathBuf {
        self.0
            .join("trials")
            .join(task.name())
            .join(format!("{}.jsonl", row.name()))
    }
    fn recording(&self, task: Task, row: Row) -> PathBuf {
        self.0
            .join("recordings")
            .join(task.name())
            .join(format!("{}.rrd", row.name()))
    }
}

fn write(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| Error::file(path, e))
}

fn to_json<T: Serialize>(path: &Path, v: &T) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| Error::file(path, e))
}

/// Checks the folder against the plan: a study there needs `resume`, and must be the same.
fn open_folder(out: &Folder, plan: &Plan, resume: bool) -> Result<()> {
    let path = out.plan();
    let bad = |reason: String| Error::Folder {
        path: out.0.clone(),
        reason,
    };
    if path.exists() {
        if !resume {
            return Err(bad(
                "holds a study: --resume to continue it, or pick another --out".into(),
            ));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::file(&path, e))?;
        let old: Plan = serde_json::from_str(&text).map_err(|e| Error::file(&path, e))?;
        if old.snapshot != plan.snapshot {
            return Err(bad(format!(
                "its study is of snapshot {:?}, not {:?}",
                old.snapshot, plan.snapshot
            )));
        }
        if !old.settings.same_study(&plan.settings) {
            return Err(bad(
                "its study has other seed, recipe, steps, latency, T_a, draws, consensus or episode \
                 length"
                    .into(),
            ));
        }
    }
    write(&path, &to_json(&path, plan)?)
}

/// Runs the study `cfg` of `catalog`'s `snapshot` into `out`: label sets, networks, every
/// cell's trials, then `study.json`, `study.md` and `study.html`.
pub fn run_study(
    catalog: &Path,
    snapshot: &str,
    out: &Path,
    cfg: &StudyConfig,
    opts: &StudyOptions,
    observe: &(dyn Fn(&StudyEvent) + Sync),
) -> Result<StudyReport> {
    let started = Instant::now();
    cfg.check()?;
    let cat = Catalog::open_existing(catalog)?;
    cat.snapshot(snapshot)?;
    let folder = Folder(out.to_path_buf());
    let plan = Plan {
        catalog: catalog.to_path_buf(),
        snapshot: snapshot.to_owned(),
        settings: cfg.clone(),
    };
    open_folder(&folder, &plan, opts.resume)?;
    let mut networks = Vec::new();
    let mut timing = Timing::default();
    let mut all = Vec::new();
    let mut report = None;
    for &task in &cfg.tasks {
        let settings = trial_settings(cfg, opts, task)?;
        for network in networks_of(&cfg.rows) {
            let (record, secs) =
                prepare(&cat, snapshot, &folder, cfg, opts, task, network, observe)?;
            timing
                .training_s
                .push((format!("{task}/{}", network.name()), secs));
            networks.push(record);
        }
        for &row in &cfg.rows {
            let cell = Cell {
                task,
                row,
                run: folder.run(task, row.network()),
                log: folder.log(task, row),
                recording: opts.record.then(|| folder.recording(task, row)),
            };
            let done = read_log(&cell.log)?
                .iter()
                .filter(|r| r.seed >= cfg.seed && r.seed < cfg.seed + cfg.trials as u64)
                .count();
            observe(&StudyEvent::Cell {
                task,
                row,
                trials: cfg.trials,
                done,
            });
            let trials = run_cell(&cell, &settings, cfg.latency_ms.is_some(), &|r| {
                observe(&StudyEvent::Trial(r))
            })?;
            all.extend(trials);
        }
        // Each finished task's column is on disk at once: a study that spans several
        // sittings (hours a network on 2 cores) shows what it has measured so far.
        timing.wall_s = started.elapsed().as_secs_f64();
        let r = StudyReport::new(
            catalog.to_path_buf(),
            snapshot.to_owned(),
            cfg.clone(),
            networks.clone(),
            all.clone(),
        );
        write_report(out, &r, &timing)?;
        report = Some(r);
    }
    // `check` refused a study without tasks.
    report.ok_or_else(|| Error::Settings {
        reason: "at least one task and one row".into(),
    })
}

/// `study.json`, `study.md` and `study.html` of `report` into `out`.
fn write_report(out: &Path, report: &StudyReport, timing: &Timing) -> Result<()> {
    let json = out.join("study.json");
    write(&json, &to_json(&json, report)?)?;
    write(&out.join("study.md"), &markdown(report, timing))?;
    write(&out.join("study.html"), &html(report, timing)?)
}

/// The robot and episodes every row's trials on `task` share.
fn trial_settings(cfg: &StudyConfig, opts: &StudyOptions, task: Task) -> Result<TrialSettings> {
    let recipe = cfg.recipe_of(task);
    let mut robot = RobotConfig {
        executed: recipe.executed,
        hand_anchor: recipe.hand_anchor,
        ..RobotConfig::default()
    };
    if let Some(ms) = cfg.latency_ms {
        robot.latency = robot.latency.with_total_s(ms * 1e-3)?;
    }
    let jobs = match opts.jobs {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    Ok(TrialSettings {
        trials: cfg.trials,
        seed: cfg.seed,
        robot,
        episodes: SimEpisodes {
            max_s: cfg.max_s,
            start_jitter_m: None,
            start_jitter_rad: None,
        },
        device: opts.device,
        jobs,
        draws: recipe.draws,
        consensus: recipe.consensus,
    })
}

/// One network of one task: its labels, then its training unless finished. Returns its
/// record and its training time, s (from its run's epochs).
#[allow(clippy::too_many_arguments)]
fn prepare(
    cat: &Catalog,
    snapshot: &str,
    folder: &Folder,
    cfg: &StudyConfig,
    opts: &StudyOptions,
    task: Task,
    network: Network,
    observe: &(dyn Fn(&StudyEvent) + Sync),
) -> Result<(NetworkRecord, f64)> {
    let labels = ensure_labels(cat, snapshot, task, network.variant)?;
    observe(&StudyEvent::Labels(&labels));
    let train_cfg = cfg.recipe.config(network.class, &cfg.recipe_of(task));
    let run = folder.run(task, network);
    let state = run_state(&run, &train_cfg, &labels)?;
    observe(&StudyEvent::Network {
        task,
        network,
        state,
    });
    let t = Training {
        labels: &labels,
        cfg: &train_cfg,
        run: run.clone(),
    };
    let (info, _) = ensure_trained(cat, &t, opts.device, &mut |e| {
        observe(&StudyEvent::Train(e))
    })?;
    let secs = info.epochs.iter().map(|e| e.seconds).sum();
    let rel = run.strip_prefix(&folder.0).unwrap_or(&run).to_path_buf();
    let record = NetworkRecord {
        task,
        network: network.name(),
        labels,
        run: rel,
        parameters: info.parameters,
        steps: info.progress.steps_done,
        offline_hand_mm: info.offline.as_ref().map(|m| m.hand_mm),
    };
    Ok((record, secs))
}
