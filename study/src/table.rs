//! The study's outcome: every trial, each cell's success with its 95 % Wilson interval and
//! failure modes, and the table in the paper's layout (success per task, the average, the
//! average time of successful trials) with the paper's figures beside ours.

use std::collections::BTreeMap;
use std::path::PathBuf;

use mumi_deploy::{Matching, wilson95};
use mumi_sim::Task;
use serde::Serialize;

use crate::config::{StudyConfig, TaskRecipe};
use crate::prepare::PinnedLabels;
use crate::rows::{Network, PaperRow, Row};
use crate::trials::TrialRecord;

/// The version of the study code, as `study.json` records it.
pub const STUDY_VERSION: &str = concat!("mumi-study/", env!("CARGO_PKG_VERSION"));

/// A row as the output defines it.
#[derive(Debug, Clone, Serialize)]
pub struct RowDefinition {
    /// The row.
    pub row: Row,
    /// Its name in the paper.
    pub title: &'static str,
    /// The network it deploys (`dp-chest`, …).
    pub network: &'static str,
    /// How its chunks are spliced in.
    pub matching: Matching,
    /// What it is.
    pub definition: &'static str,
    /// The paper's figures.
    pub paper: PaperRow,
}

impl RowDefinition {
    /// Of `row`.
    pub fn of(row: Row) -> Self {
        Self {
            row,
            title: row.title(),
            network: row.network().name(),
            matching: row.matching(),
            definition: row.definition(),
            paper: row.paper(),
        }
    }
}

/// A network the study trained (or found trained).
#[derive(Debug, Clone, Serialize)]
pub struct NetworkRecord {
    /// Its task.
    pub task: Task,
    /// Which network.
    pub network: &'static str,
    /// Its labels and the snapshot pinning them.
    pub labels: PinnedLabels,
    /// Its run folder, relative to the study folder.
    pub run: PathBuf,
    /// Trainable parameters.
    pub parameters: i64,
    /// Optimiser steps taken.
    pub steps: u64,
    /// Offline hand position error of its EMA weights on the validation sessions, mm.
    pub offline_hand_mm: Option<f64>,
}

/// One row on one task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellSummary {
    /// The task.
    pub task: Task,
    /// The row.
    pub row: Row,
    /// Trials.
    pub trials: usize,
    /// Successful trials.
    pub successes: usize,
    /// Success rate, %.
    pub success_pct: f64,
    /// Its 95 % Wilson interval, %.
    pub ci95_pct: [f64; 2],
    /// Mean length of the successful trials, s (`None` without one).
    pub mean_success_time_s: Option<f64>,
    /// Failed trials by the first sub-goal they missed, most frequent first.
    pub failure_modes: Vec<(String, usize)>,
    /// The paper's success on the task, %.
    pub paper_pct: f64,
}

impl CellSummary {
    /// Of `trials`, all of one row on one task.
    pub fn of(task: Task, row: Row, trials: &[TrialRecord]) -> Self {
        let n = trials.len();
        let k = trials.iter().filter(|t| t.success).count();
        let times: Vec<f64> = trials
            .iter()
            .filter(|t| t.success)
            .map(|t| t.duration_s)
            .collect();
        let mut modes: BTreeMap<String, usize> = BTreeMap::new();
        for g in trials.iter().filter_map(|t| t.failed_goal.clone()) {
            *modes.entry(g).or_default() += 1;
        }
        let mut failure_modes: Vec<(String, usize)> = modes.into_iter().collect();
        failure_modes.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let [lo, hi] = wilson95(k, n);
        Self {
            task,
            row,
            trials: n,
            successes: k,
            success_pct: pct(k, n),
            ci95_pct: [100.0 * lo, 100.0 * hi],
            mean_success_time_s: mean(&times),
            failure_modes,
            paper_pct: row.paper().on(task),
        }
    }
}

/// A row of the table over the study's tasks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRow {
    /// The row.
    pub row: Row,
    /// Average success over the tasks measured, % (the pooled trials: every task has as
    /// many).
    pub average_pct: f64,
    /// Its 95 % Wilson interval, %.
    pub average_ci95_pct: [f64; 2],
    /// Mean over the tasks measured of their successful trials' mean length, s.
    pub average_time_s: Option<f64>,
    /// The paper's average over the same tasks, %: those measured, or all of the study's
    /// while none is.
    pub paper_average_pct: f64,
    /// The tasks the averages are over: those with trials (fewer than the study's while a
    /// study that runs task by task is under way).
    pub tasks_measured: usize,
}

impl TableRow {
    /// Of `row`'s cells. The averages are over the cells with trials, so a study cut off
    /// after some tasks compares like with like against the paper.
    pub fn of(row: Row, cells: &[&CellSummary]) -> Self {
        let measured: Vec<&CellSummary> = cells.iter().copied().filter(|c| c.trials > 0).collect();
        let n: usize = measured.iter().map(|c| c.trials).sum();
        let k: usize = measured.iter().map(|c| c.successes).sum();
        let [lo, hi] = wilson95(k, n);
        let times: Vec<f64> = measured
            .iter()
            .filter_map(|c| c.mean_success_time_s)
            .collect();
        let paper_of = if measured.is_empty() {
            cells
        } else {
            &measured
        };
        let paper: Vec<f64> = paper_of.iter().map(|c| c.paper_pct).collect();
        Self {
            row,
            average_pct: pct(k, n),
            average_ci95_pct: [100.0 * lo, 100.0 * hi],
            average_time_s: mean(&times),
            paper_average_pct: mean(&paper).unwrap_or(0.0),
            tasks_measured: measured.len(),
        }
    }
}

/// How one task was trained and run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TaskRecipeRecord {
    /// The task.
    pub task: Task,
    /// Its settings.
    pub recipe: TaskRecipe,
}

/// Everything `study.json` holds. The same snapshot and settings give the same file on one
/// CPU: it holds no wall-clock time.
#[derive(Debug, Clone, Serialize)]
pub struct StudyReport {
    /// The study code ([`STUDY_VERSION`]).
    pub code_version: &'static str,
    /// The catalog.
    pub catalog: PathBuf,
    /// The snapshot the demonstrations came from.
    pub snapshot: String,
    /// The settings.
    pub settings: StudyConfig,
    /// How each task's networks were trained and its trials run (the recipe's settings
    /// with the study's overrides), in the settings' task order.
    pub recipes: Vec<TaskRecipeRecord>,
    /// The rows measured, as defined.
    pub rows: Vec<RowDefinition>,
    /// The networks, with their label sets and run folders.
    pub networks: Vec<NetworkRecord>,
    /// Every cell.
    pub cells: Vec<CellSummary>,
    /// The table's rows.
    pub table: Vec<TableRow>,
    /// Every trial, by task, row and seed.
    pub trials: Vec<TrialRecord>,
}

impl StudyReport {
    /// The report of `trials` (every cell's, of `settings`' tasks and rows).
    pub fn new(
        catalog: PathBuf,
        snapshot: String,
        settings: StudyConfig,
        networks: Vec<NetworkRecord>,
        mut trials: Vec<TrialRecord>,
    ) -> Self {
        let order = |t: &TrialRecord| {
            let task = settings.tasks.iter().position(|&x| x == t.task);
            let row = settings.rows.iter().position(|&x| x == t.row);
            (task, row, t.seed)
        };
        trials.sort_by_key(order);
        let mut cells = Vec::new();
        for &task in &settings.tasks {
            for &row in &settings.rows {
                let of: Vec<TrialRecord> = trials
                    .iter()
                    .filter(|t| t.task == task && t.row == row)
                    .cloned()
                    .collect();
                cells.push(CellSummary::of(task, row, &of));
            }
        }
        let table = settings
            .rows
            .iter()
            .map(|&row| {
                let of: Vec<&CellSummary> = cells.iter().filter(|c| c.row == row).collect();
                TableRow::of(row, &of)
            })
            .collect();
        let rows = settings
            .rows
            .iter()
            .map(|&r| RowDefinition::of(r))
            .collect();
        let recipes = settings
            .tasks
            .iter()
            .map(|&task| TaskRecipeRecord {
                task,
                recipe: settings.recipe_of(task),
            })
            .collect();
        Self {
            code_version: STUDY_VERSION,
            catalog,
            snapshot,
            settings,
            recipes,
            rows,
            networks,
            cells,
            table,
            trials,
        }
    }

    /// The cell of `row` on `task`.
    pub fn cell(&self, task: Task, row: Row) -> Option<&CellSummary> {
        self.cells.iter().find(|c| c.task == task && c.row == row)
    }
}

/// `k` of `n` in %, 0 when `n` is 0.
fn pct(k: usize, n: usize) -> f64 {
    if n == 0 {
        0.0
    } else {
        100.0 * k as f64 / n as f64
    }
}

fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The paper's column heading of `task`.
pub fn task_title(task: Task) -> &'static str {
    match task {
        Task::TeaBagPlacement => "Tea Bag Placement",
        Task::TurnOffTheLight => "Turn off the light",
        Task::BookPlacement => "Book placement",
        Task::HouseholdManipulation => "Household Manipulation",
    }
}

/// Networks needed by `rows`, in row order without repeats.
pub fn networks_of(rows: &[Row]) -> Vec<Network> {
    let mut out: Vec<Network> = Vec::new();
    for r in rows {
        if !out.contains(&r.network()) {
            out.push(r.network());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_deploy::LatencyMs;

    fn trial(task: Task, row: Row, seed: u64, success: bool) -> TrialRecord {
        TrialRecord {
            task,
            row,
            seed,
            success,
            duration_s: 10.0 + seed as f64,
            outcome: if success { "success" } else { "timed_out" }.into(),
            failed_goal: (!success).then(|| "press switch".to_string()),
            failure: None,
            splices: 1,
            i_star_mean: 1.0,
            i_star_std: 0.0,
            backward_corrections: 0,
            latency_ms: LatencyMs::default(),
        }
    }

    #[test]
    fn cells_and_rows_pool_their_trials_with_wilson_intervals() {
        let settings = StudyConfig {
            tasks: vec![Task::TurnOffTheLight, Task::BookPlacement],
            rows: vec![Row::MobileUmi, Row::DpChest],
            trials: 4,
            ..StudyConfig::default()
        };
        let mut trials = Vec::new();
        for &task in &settings.tasks {
            for seed in 0..4 {
                // Mobile UMI succeeds 3 of 4, DP 1 of 4, on both tasks.
                trials.push(trial(task, Row::DpChest, seed, seed == 0));
                trials.push(trial(task, Row::MobileUmi, seed, seed != 3));
            }
        }
        let r = StudyReport::new("c".into(), "v1".into(), settings, vec![], trials);
        let c = r.cell(Task::BookPlacement, Row::MobileUmi).unwrap();
        assert_eq!((c.trials, c.successes), (4, 3));
        assert_eq!(c.success_pct, 75.0);
        assert!((c.ci95_pct[0] - 30.06).abs() < 0.1 && (c.ci95_pct[1] - 95.44).abs() < 0.1);
        assert_eq!(c.mean_success_time_s, Some(11.0));
        assert_eq!(c.failure_modes, vec![("press switch".to_string(), 1)]);
        assert_eq!(c.paper_pct, 80.0);
        let umi = &r.table[0];
        assert_eq!(umi.row, Row::MobileUmi);
        assert_eq!(umi.average_pct, 75.0);
        assert_eq!(umi.paper_average_pct, 85.0);
        assert_eq!(r.table[1].average_pct, 25.0);
        // Trials are ordered by the settings' tasks, then rows, then seed.
        assert_eq!(r.trials[0].task, Task::TurnOffTheLight);
        assert_eq!(r.trials[0].row, Row::MobileUmi);
        assert_eq!(r.trials[4].row, Row::DpChest);
        assert_eq!(networks_of(&Row::ALL).len(), 4);
        let md = crate::render::markdown(&r, &crate::render::Timing::default());
        assert!(!md.contains("Under way"), "{md}");
    }

    #[test]
    fn a_study_under_way_averages_over_the_tasks_it_measured() {
        let settings = StudyConfig {
            tasks: vec![Task::TurnOffTheLight, Task::BookPlacement],
            rows: vec![Row::MobileUmi],
            trials: 4,
            ..StudyConfig::default()
        };
        // The light measured (2 of 4), the book not yet.
        let trials = (0..4)
            .map(|seed| trial(Task::TurnOffTheLight, Row::MobileUmi, seed, seed < 2))
            .collect();
        let r = StudyReport::new("c".into(), "v1".into(), settings.clone(), vec![], trials);
        let umi = &r.table[0];
        assert_eq!(umi.tasks_measured, 1);
        assert_eq!(umi.average_pct, 50.0);
        // The paper's light, not the mean of its light (90) and book (80).
        assert_eq!(umi.paper_average_pct, 90.0);
        assert_eq!(umi.average_time_s, Some(10.5));
        let md = crate::render::markdown(&r, &crate::render::Timing::default());
        assert!(
            md.contains("Under way: Book placement still to run"),
            "{md}"
        );
        // The chart draws the book's paper tick but no bar or interval for it.
        let all = (0..4)
            .flat_map(|seed| {
                [Task::TurnOffTheLight, Task::BookPlacement]
                    .map(|task| trial(task, Row::MobileUmi, seed, seed < 2))
            })
            .collect();
        let full = StudyReport::new("c".into(), "v1".into(), settings.clone(), vec![], all);
        let count = |r: &StudyReport, tag: &str| {
            crate::render::chart_svg(r)
                .unwrap_or_else(|e| panic!("{e}"))
                .matches(tag)
                .count()
        };
        for tag in ["<rect", "<polyline"] {
            assert_eq!(count(&r, tag) + 1, count(&full, tag), "{tag}");
        }
        let none = StudyReport::new("c".into(), "v1".into(), settings, vec![], vec![]);
        assert_eq!(none.table[0].tasks_measured, 0);
        assert_eq!(none.table[0].paper_average_pct, 85.0);
    }
}
