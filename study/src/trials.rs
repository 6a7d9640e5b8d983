//! A cell of the table — one row on one task — as trials on the simulated robot: the same
//! seeds for every row, run in parallel over the cores, each appended to the cell's log as it
//! finishes so that an interrupted study resumes where it stopped.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use mumi_deploy::{
    EpisodeRecorder, EpisodeSummary, LatencyMs, LearnedPolicy, RobotConfig, SimEpisodes,
    plan_trials, rig_of_run,
};
use mumi_sim::Task;
use mumi_training::{Consensus, Policy, Precision, RunInfo};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rows::Row;

/// One trial, as `study.json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// The task.
    pub task: Task,
    /// The row.
    pub row: Row,
    /// Its seed (scene, start, actuation noise, the policy's noise).
    pub seed: u64,
    /// Every sub-goal reached.
    pub success: bool,
    /// Episode length, s of simulated time.
    pub duration_s: f64,
    /// `success`, `timed_out` or `stopped`.
    pub outcome: String,
    /// The first sub-goal missed (`None` on success).
    pub failed_goal: Option<String>,
    /// Why it failed, with the missed sub-goal's closest and final distance.
    pub failure: Option<String>,
    /// Chunks spliced in.
    pub splices: usize,
    /// Mean `i*`, the waypoint each chunk was spliced in at.
    pub i_star_mean: f64,
    /// Standard deviation of `i*`.
    pub i_star_std: f64,
    /// Splices whose first executed base waypoint lay behind the robot.
    pub backward_corrections: usize,
    /// The latency split, ms.
    pub latency_ms: LatencyMs,
}

impl TrialRecord {
    fn of(task: Task, row: Row, seed: u64, s: &EpisodeSummary) -> Self {
        Self {
            task,
            row,
            seed,
            success: s.success,
            duration_s: s.duration_s,
            outcome: s.outcome.clone(),
            failed_goal: s.failure_mode(),
            failure: s.failure.clone(),
            splices: s.splices,
            i_star_mean: s.i_star_mean,
            i_star_std: s.i_star_std,
            backward_corrections: s.backward_corrections,
            latency_ms: s.latency_ms,
        }
    }
}

/// The trials of a cell finished so far: the lines of its log. A last line cut short (the
/// study was stopped while writing it) is dropped; any other bad line is an error naming
/// the file and line.
pub fn read_log(path: &Path) -> Result<Vec<TrialRecord>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::file(path, e)),
    };
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let complete = text.ends_with('\n');
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        match serde_json::from_str::<TrialRecord>(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() && !complete => {
                tracing::warn!("{path:?}: dropping the cut-short last line");
            }
            Err(e) => return Err(Error::file(path, format!("line {}: {e}", i + 1))),
        }
    }
    Ok(out)
}

/// One cell to run.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The task.
    pub task: Task,
    /// The row.
    pub row: Row,
    /// The run folder of the row's network for the task.
    pub run: PathBuf,
    /// The trials' log (JSON lines).
    pub log: PathBuf,
    /// Where the first trial's Rerun recording goes (`None`: none).
    pub recording: Option<PathBuf>,
}

/// How every cell's trials run.
#[derive(Debug, Clone)]
pub struct TrialSettings {
    /// Trials per cell.
    pub trials: usize,
    /// The first trial's seed.
    pub seed: u64,
    /// The robot (latency, `T_a`, the hand anchor); each row sets its matching.
    pub robot: RobotConfig,
    /// Episode limits and start randomisation (the protocol's).
    pub episodes: SimEpisodes,
    /// Where the networks run.
    pub device: tch::Device,
    /// Trials at once.
    pub jobs: usize,
    /// Chunks drawn per observation.
    pub draws: usize,
    /// How the draws become the executed chunk.
    pub consensus: Consensus,
}

/// Runs the trials of `cell` not in its log yet, appending each to the log as it finishes
/// (and calling `done` with it); returns all the cell's trials, by seed. `fixed_latency`:
/// chunks take the robot config's network time instead of their measured time.
pub fn run_cell(
    cell: &Cell,
    s: &TrialSettings,
    fixed_latency: bool,
    done: &(dyn Fn(&TrialRecord) + Sync),
) -> Result<Vec<TrialRecord>> {
    let wanted = plan_trials(cell.task, s.trials, s.seed);
    let mut have: Vec<TrialRecord> = read_log(&cell.log)?
        .into_iter()
        .filter(|r| r.task == cell.task && r.row == cell.row)
        .filter(|r| wanted.iter().any(|e| e.seed == r.seed))
        .collect();
    have.sort_by_key(|r| r.seed);
    have.dedup_by_key(|r| r.seed);
    let todo: Vec<_> = wanted
        .into_iter()
        .filter(|e| have.binary_search_by_key(&e.seed, |r| r.seed).is_err())
        .collect();
    if todo.is_empty() {
        return Ok(have);
    }
    let mut robot = s.robot.clone();
    robot.matching = cell.row.matching();
    let info = RunInfo::read(&cell.run)?;
    let rig = rig_of_run(&info);
    let load = || -> Result<LearnedPolicy> {
        let mut policy = Policy::load(&cell.run, s.device, Precision::F32)?;
        policy.set_draws(s.draws, s.consensus);
        Ok(LearnedPolicy::of_run(
            &cell.run,
            policy,
            fixed_latency.then_some(s.robot.latency.network_s),
            &robot,
        )?)
    };
    // Refuse a run that cannot deploy before any trial starts.
    drop(load()?);
    let dirs = [Some(&cell.log), cell.recording.as_ref()];
    for dir in dirs.into_iter().flatten().filter_map(|p| p.parent()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
    }
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&cell.log)
        .map_err(|e| Error::file(&cell.log, e))?;
    let log = Mutex::new(log);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(s.jobs.max(1))
        .build()
        .map_err(|e| Error::Settings {
            reason: format!("a pool of {} trial threads: {e}", s.jobs),
        })?;
    let first_seed = s.seed;
    let results: Vec<Result<TrialRecord>> = pool.install(|| {
        todo.par_iter()
            .map_init(
                || {
                    // One libtorch thread per trial: the trials are the parallelism, and a
                    // trial's numbers do not depend on how many run at once.
                    tch::set_num_threads(1);
                    load()
                },
                |policy, ep| {
                    let policy = policy.as_mut().map_err(|e| Error::Run {
                        path: cell.run.clone(),
                        reason: e.to_string(),
                    })?;
                    let record = cell.recording.as_ref().filter(|_| ep.seed == first_seed);
                    let summary = match record {
                        Some(path) => {
                            let rec = mumi_viz::Recorder::to_file("mumi-study", path)?;
                            let mut tick = 0;
                            let mut logger = EpisodeRecorder::new(&rec, 0, &robot.mount, &mut tick);
                            let s = s.episodes.run_simulated(
                                ep,
                                &rig,
                                &robot,
                                policy,
                                None,
                                &mut |e| logger.log(e),
                            )?;
                            logger.finish();
                            rec.blueprint(&mumi_viz::deploy::deploy_blueprint(1))?;
                            rec.flush()?;
                            s
                        }
                        None => {
                            s.episodes
                                .run_simulated(ep, &rig, &robot, policy, None, &mut |_| {})?
                        }
                    };
                    let r = TrialRecord::of(cell.task, cell.row, ep.seed, &summary);
                    append(&log, &cell.log, &r)?;
                    done(&r);
                    Ok(r)
                },
            )
            .collect()
    });
    for r in results {
        have.push(r?);
    }
    have.sort_by_key(|r| r.seed);
    Ok(have)
}

/// Appends `r` as one line to the log and flushes it.
fn append(log: &Mutex<std::fs::File>, path: &Path, r: &TrialRecord) -> Result<()> {
    let mut line = serde_json::to_string(r).map_err(|e| Error::file(path, e))?;
    line.push('\n');
    let mut f = log
        .lock()
        .map_err(|_| Error::file(path, "a trial thread panicked"))?;
    f.write_all(line.as_bytes())
        .and_then(|()| f.flush())
        .map_err(|e| Error::file(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seed: u64) -> TrialRecord {
        TrialRecord {
            task: Task::TurnOffTheLight,
            row: Row::MobileUmi,
            seed,
            success: seed.is_multiple_of(2),
            duration_s: 20.0,
            outcome: "success".into(),
            failed_goal: None,
            failure: None,
            splices: 10,
            i_star_mean: 1.2,
            i_star_std: 0.4,
            backward_corrections: 0,
            latency_ms: LatencyMs::default(),
        }
    }

    #[test]
    fn a_log_cut_short_keeps_its_whole_lines_and_a_bad_line_is_named() {
        let d = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = d.path().join("cell.jsonl");
        assert!(read_log(&p).unwrap_or_default().is_empty());
        let line = |s| serde_json::to_string(&record(s)).unwrap_or_default();
        let cut = &line(2)[..20];
        std::fs::write(&p, format!("{}\n{}\n{cut}", line(0), line(1))).unwrap_or(());
        let got = read_log(&p).unwrap_or_default();
        assert_eq!(got, vec![record(0), record(1)]);
        std::fs::write(&p, format!("{}\n{cut}\n{}\n", line(0), line(1))).unwrap_or(());
        let e = read_log(&p).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("cell.jsonl") && e.contains("line 2"), "{e}");
    }
}
