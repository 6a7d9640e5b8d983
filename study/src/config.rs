//! What a study runs: its tasks and rows, the trials, the training recipe and the execution
//! settings, per task as the closed-loop work found them.

use mumi_deploy::HandAnchor;
use mumi_sim::Task;
use mumi_training::{Consensus, Preset, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rows::{PolicyClass, Row};

/// How the study's networks are trained and run: one preset pair, the diffusion policy's and
/// ACT's, sharing images, encoder and schedule, and per task the settings of
/// [`TaskRecipe`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Recipe {
    /// The closed-loop recipe that learns the simulated tasks on 2 CPU cores: the `sim`
    /// preset (8000 optimiser steps, 16 000 for the household's 200 long demonstrations;
    /// ~30–70 minutes a network) and `act-sim` beside it, each task trained and executed
    /// as the README's table of closed-loop results says ([`Recipe::task`]).
    Sim,
    /// The `tiny` and `act-tiny` presets with their own epochs, one draw, `T_a` 2: minutes
    /// a network, for smoke tests.
    Tiny,
}

/// How one task's networks are trained beyond the recipe's preset, and how every row's
/// chunks run on the robot: the closed-loop work's settings for the task (README's table,
/// BENCHMARKS.md's sweeps), so the study's Mobile UMI row is the best configuration
/// measured there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TaskRecipe {
    /// Optimiser steps per network (`None`: the preset's own schedule).
    pub steps: Option<u64>,
    /// Share of training samples whose previous motion `Δs_{t-1}` is zeroed
    /// ([`TrainConfig::delta_state_dropout`]), in `[0, 1]`.
    pub delta_state_dropout: f64,
    /// Waypoints executed per chunk before the next is due, `T_a`.
    pub executed: usize,
    /// Chunks a diffusion row draws per observation (ACT, deterministic, draws one).
    pub draws: usize,
    /// How the draws become the executed chunk.
    pub consensus: Consensus,
    /// Where a chunk's hand waypoints start, and the hand the policy observes.
    pub hand_anchor: HandAnchor,
}

impl Recipe {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Recipe::Sim => "sim",
            Recipe::Tiny => "tiny",
        }
    }

    /// The settings of `task` (BENCHMARKS.md, "Closed loop in simulation"):
    /// - the light: 8000 steps; `T_a` 2 and the mean of 8 draws (94 % of 50);
    /// - the tea bag: 8000 steps, trained with `Δs_{t-1}` dropped from half the samples
    ///   (36 % of 50 against 28 % without it, not separated); `T_a` 8, the mean of 8, the
    ///   target hand anchor (the arm's lag otherwise puts the hand 9 cm beside the bag);
    /// - the book: as the tea bag (with the dropout its turn to table B is no longer short
    ///   on average);
    /// - the household: 16 000 steps (8000 see its 200 demonstrations four times and underfit
    ///   them), the same dropout, `T_a` 8 and the draws held to the plan being executed
    ///   (coherent: its presses 23 → 47 of 100), the measured hand.
    pub fn task(self, task: Task) -> TaskRecipe {
        let base = TaskRecipe {
            steps: Some(SIM_STEPS),
            delta_state_dropout: 0.0,
            executed: 8,
            draws: 8,
            consensus: Consensus::Mean,
            hand_anchor: HandAnchor::Target,
        };
        match (self, task) {
            (Recipe::Tiny, _) => TaskRecipe {
                steps: None,
                executed: 2,
                draws: 1,
                consensus: Consensus::Medoid,
                hand_anchor: HandAnchor::Measured,
                ..base
            },
            (Recipe::Sim, Task::TurnOffTheLight) => TaskRecipe {
                executed: 2,
                hand_anchor: HandAnchor::Measured,
                ..base
            },
            (Recipe::Sim, Task::TeaBagPlacement | Task::BookPlacement) => TaskRecipe {
                delta_state_dropout: 0.5,
                ..base
            },
            (Recipe::Sim, Task::HouseholdManipulation) => TaskRecipe {
                steps: Some(2 * SIM_STEPS),
                delta_state_dropout: 0.5,
                consensus: Consensus::Coherent,
                hand_anchor: HandAnchor::Measured,
                ..base
            },
        }
    }

    /// The training config of `class` for a task trained as `task` says.
    pub fn config(self, class: PolicyClass, task: &TaskRecipe) -> TrainConfig {
        let preset = match (self, class) {
            (Recipe::Sim, PolicyClass::Diffusion) => Preset::Sim,
            (Recipe::Sim, PolicyClass::Act) => Preset::ActSim,
            (Recipe::Tiny, PolicyClass::Diffusion) => Preset::Tiny,
            (Recipe::Tiny, PolicyClass::Act) => Preset::ActTiny,
        };
        let mut cfg = preset.config();
        cfg.steps = task.steps.or(cfg.steps);
        cfg.delta_state_dropout = task.delta_state_dropout;
        cfg
    }
}

/// The sim recipe's optimiser steps: the light task's measured recipe on 100 demonstrations
/// (BENCHMARKS.md: 8000 steps, 81 % of 100 trials at 142 ms with T_a 2).
pub const SIM_STEPS: u64 = 8000;

/// A study's settings. Defaults: the paper's four tasks and seven rows, 100 trials each from
/// seed 1000, the sim recipe with each task's settings ([`Recipe::task`]), Δ = 142 ms, 120 s
/// episodes. `steps`, `executed`, `draws` and `consensus` override the task's settings for
/// every task when set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    /// Tasks, in the table's order. Default: all four.
    pub tasks: Vec<Task>,
    /// Rows, in the table's order. Default: all seven.
    pub rows: Vec<Row>,
    /// Trials per row and task. Default 100 (the paper's).
    pub trials: usize,
    /// The first trial's seed; trial `i` of every row has seed `seed + i`, so every row
    /// meets the same scenes and starts. Default 1000.
    pub seed: u64,
    /// The training recipe. Default sim.
    pub recipe: Recipe,
    /// Optimiser steps per network. Default `None`: the task's.
    pub steps: Option<u64>,
    /// End-to-end latency Δ, ms, split as the paper's robot splits it (33 ms input, 22 ms
    /// dispatch, the rest network): fixed, so the outcome does not depend on the machine's
    /// load. `None`: the network's measured time. Default 142.
    pub latency_ms: Option<f64>,
    /// Waypoints executed per chunk before the next is due, `T_a`. Default `None`: the
    /// task's.
    pub executed: Option<usize>,
    /// Episode time limit, s. Default 120.
    pub max_s: f64,
    /// Chunks a diffusion policy draws per observation (`Policy::set_draws`); ACT,
    /// deterministic, draws one. Default `None`: the task's (a plan written before the
    /// task recipes, without the field, drew 1).
    #[serde(default = "one")]
    pub draws: Option<usize>,
    /// How the draws become the executed chunk. Default `None`: the task's (a plan
    /// written before the task recipes, without the field, took the medoid).
    #[serde(default = "medoid")]
    pub consensus: Option<Consensus>,
}

fn one() -> Option<usize> {
    Some(1)
}

fn medoid() -> Option<Consensus> {
    Some(Consensus::Medoid)
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            tasks: Task::ALL.to_vec(),
            rows: Row::ALL.to_vec(),
            trials: 100,
            seed: 1000,
            recipe: Recipe::Sim,
            steps: None,
            latency_ms: Some(142.0),
            executed: None,
            max_s: 120.0,
            draws: None,
            consensus: None,
        }
    }
}

impl StudyConfig {
    /// How `task` is trained and run: its recipe's settings with this study's overrides.
    pub fn recipe_of(&self, task: Task) -> TaskRecipe {
        let r = self.recipe.task(task);
        TaskRecipe {
            steps: self.steps.or(r.steps),
            executed: self.executed.unwrap_or(r.executed),
            draws: self.draws.unwrap_or(r.draws),
            consensus: self.consensus.unwrap_or(r.consensus),
            ..r
        }
    }

    /// Refuses settings that cannot run.
    pub fn check(&self) -> Result<()> {
        let bad = |reason: &str| {
            Err(Error::Settings {
                reason: reason.into(),
            })
        };
        if self.tasks.is_empty() || self.rows.is_empty() {
            return bad("at least one task and one row");
        }
        if self.trials == 0 {
            return bad("trials must be at least 1");
        }
        if self.executed == Some(0) {
            return bad("executed (T_a) must be at least 1");
        }
        if self.draws == Some(0) {
            return bad("draws must be at least 1");
        }
        if !(self.max_s.is_finite() && self.max_s > 0.0) {
            return bad("max_s must be a positive number of seconds");
        }
        if self.steps == Some(0) {
            return bad("steps must be at least 1");
        }
        if self
            .latency_ms
            .is_some_and(|ms| !(ms.is_finite() && ms >= 0.0))
        {
            return bad("latency_ms must be 0 or more");
        }
        Ok(())
    }

    /// What a resumed study must share with the one it continues: everything but the tasks,
    /// rows and trial count (cells are independent, and trial `i` has the same seed
    /// whatever the count).
    pub(crate) fn same_study(&self, other: &StudyConfig) -> bool {
        let key = |c: &StudyConfig| {
            (
                c.seed,
                c.recipe,
                c.steps,
                c.latency_ms.map(f64::to_bits),
                c.executed,
                c.max_s.to_bits(),
                c.draws,
                c.consensus,
            )
        };
        key(self) == key(other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipes_share_images_encoder_and_schedule_across_classes() {
        for recipe in [Recipe::Sim, Recipe::Tiny] {
            for task in Task::ALL {
                let t = recipe.task(task);
                let dp = recipe.config(PolicyClass::Diffusion, &t);
                let act = recipe.config(PolicyClass::Act, &t);
                assert_eq!(dp.image_crop, act.image_crop);
                assert_eq!(dp.steps, act.steps);
                assert_eq!(dp.epochs, act.epochs);
                assert_eq!(dp.lr, act.lr);
                assert_eq!(dp.delta_state_dropout, act.delta_state_dropout);
                assert_eq!(dp.policy.encoder_width, act.policy.encoder_width);
                assert_eq!(dp.policy.encoder_pooling, act.policy.encoder_pooling);
                assert_ne!(dp.policy.model, act.policy.model);
            }
        }
        let sim = |task| Recipe::Sim.task(task);
        let dp = |task| Recipe::Sim.config(PolicyClass::Diffusion, &sim(task));
        assert_eq!(dp(Task::TurnOffTheLight).steps, Some(SIM_STEPS));
        assert_eq!(dp(Task::HouseholdManipulation).steps, Some(2 * SIM_STEPS));
        assert_eq!(dp(Task::BookPlacement).delta_state_dropout, 0.5);
        assert_eq!(dp(Task::TeaBagPlacement).delta_state_dropout, 0.5);
        assert_eq!(dp(Task::TurnOffTheLight).delta_state_dropout, 0.0);
        // The README's table of closed-loop results, task by task.
        let light = sim(Task::TurnOffTheLight);
        assert_eq!((light.executed, light.draws), (2, 8));
        assert_eq!(light.consensus, Consensus::Mean);
        assert_eq!(sim(Task::TeaBagPlacement).hand_anchor, HandAnchor::Target);
        assert_eq!(sim(Task::BookPlacement).executed, 8);
        let house = sim(Task::HouseholdManipulation);
        assert_eq!(house.consensus, Consensus::Coherent);
        assert_eq!(house.hand_anchor, HandAnchor::Measured);
        // The tiny recipe keeps each preset's own schedule.
        let tiny = Recipe::Tiny.task(Task::BookPlacement);
        assert_eq!(
            Recipe::Tiny.config(PolicyClass::Act, &tiny).steps,
            Preset::ActTiny.config().steps
        );
    }

    #[test]
    fn a_studys_overrides_apply_to_every_task_and_the_rest_stays_the_tasks() {
        let cfg = StudyConfig {
            steps: Some(30),
            executed: Some(4),
            ..Default::default()
        };
        for task in Task::ALL {
            let r = cfg.recipe_of(task);
            let own = Recipe::Sim.task(task);
            assert_eq!((r.steps, r.executed), (Some(30), 4));
            assert_eq!((r.draws, r.consensus), (own.draws, own.consensus));
            assert_eq!(r.hand_anchor, own.hand_anchor);
            assert_eq!(r.delta_state_dropout, own.delta_state_dropout);
        }
        let plain = StudyConfig::default();
        assert_eq!(
            plain.recipe_of(Task::BookPlacement),
            Recipe::Sim.task(Task::BookPlacement)
        );
    }

    #[test]
    fn settings_that_cannot_run_are_refused() {
        assert!(StudyConfig::default().check().is_ok());
        for bad in [
            StudyConfig {
                trials: 0,
                ..Default::default()
            },
            StudyConfig {
                rows: vec![],
                ..Default::default()
            },
            StudyConfig {
                latency_ms: Some(-1.0),
                ..Default::default()
            },
            StudyConfig {
                executed: Some(0),
                ..Default::default()
            },
            StudyConfig {
                draws: Some(0),
                ..Default::default()
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
        let more = StudyConfig {
            trials: 200,
            tasks: vec![Task::BookPlacement],
            ..Default::default()
        };
        assert!(more.same_study(&StudyConfig::default()));
        let other = StudyConfig {
            executed: Some(8),
            ..Default::default()
        };
        assert!(!other.same_study(&StudyConfig::default()));
        let sampled = StudyConfig {
            draws: Some(8),
            ..Default::default()
        };
        assert!(!sampled.same_study(&StudyConfig::default()));
        let held = StudyConfig {
            consensus: Some(Consensus::Coherent),
            ..Default::default()
        };
        assert!(!held.same_study(&StudyConfig::default()));
        // A plan written before `draws` and `consensus` reads as one draw, its medoid; a
        // new plan's own choice (the task's) reads back as written.
        let mut json = serde_json::to_value(StudyConfig::default()).unwrap();
        let back: StudyConfig = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(back, StudyConfig::default());
        json.as_object_mut().unwrap().remove("draws");
        json.as_object_mut().unwrap().remove("consensus");
        let old: StudyConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.draws, Some(1));
        assert_eq!(old.consensus, Some(Consensus::Medoid));
    }
}
