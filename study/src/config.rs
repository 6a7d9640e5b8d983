//! What a study runs: its tasks and rows, the trials, the training recipe and the execution
//! settings every row shares.

use mumi_sim::Task;
use mumi_training::{Preset, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::rows::{PolicyClass, Row};

/// How the study's networks are trained: one preset pair, the diffusion policy's and ACT's,
/// sharing images, encoder and schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Recipe {
    /// The closed-loop recipe that learns the simulated tasks on 2 CPU cores: the `sim`
    /// preset at 8000 optimiser steps (~30 minutes a network) and `act-sim` beside it.
    Sim,
    /// The `tiny` and `act-tiny` presets: minutes a network, for smoke tests.
    Tiny,
}

impl Recipe {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Recipe::Sim => "sim",
            Recipe::Tiny => "tiny",
        }
    }

    /// The training config of `class`, with `steps` optimiser steps (the recipe's when
    /// `None`: 8000 for sim, the tiny preset's epochs for tiny).
    pub fn config(self, class: PolicyClass, steps: Option<u64>) -> TrainConfig {
        let preset = match (self, class) {
            (Recipe::Sim, PolicyClass::Diffusion) => Preset::Sim,
            (Recipe::Sim, PolicyClass::Act) => Preset::ActSim,
            (Recipe::Tiny, PolicyClass::Diffusion) => Preset::Tiny,
            (Recipe::Tiny, PolicyClass::Act) => Preset::ActTiny,
        };
        let mut cfg = preset.config();
        let recipe_steps = match self {
            Recipe::Sim => Some(SIM_STEPS),
            Recipe::Tiny => cfg.steps,
        };
        cfg.steps = steps.or(recipe_steps);
        cfg
    }
}

/// The sim recipe's optimiser steps: the light task's measured recipe on 100 demonstrations
/// (BENCHMARKS.md: 8000 steps, 81 % of 100 trials at 142 ms with T_a 2).
pub const SIM_STEPS: u64 = 8000;

/// A study's settings. Defaults: the paper's four tasks and seven rows, 100 trials each from
/// seed 1000, the sim recipe, Δ = 142 ms, `T_a` = 2, 120 s episodes.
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
    /// Optimiser steps per network (the recipe's when `None`).
    pub steps: Option<u64>,
    /// End-to-end latency Δ, ms, split as the paper's robot splits it (33 ms input, 22 ms
    /// dispatch, the rest network): fixed, so the outcome does not depend on the machine's
    /// load. `None`: the network's measured time. Default 142.
    pub latency_ms: Option<f64>,
    /// Waypoints executed per chunk before the next is due, `T_a`. Default 2 (the
    /// closed-loop recipe's; BENCHMARKS.md).
    pub executed: usize,
    /// Episode time limit, s. Default 120.
    pub max_s: f64,
    /// Chunks a diffusion policy draws per observation, executing their medoid
    /// (`Policy::set_draws`); ACT, deterministic, draws one. Default 1 (absent from
    /// plans written before it: 1).
    #[serde(default = "one")]
    pub draws: usize,
}

fn one() -> usize {
    1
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
            executed: 2,
            max_s: 120.0,
            draws: 1,
        }
    }
}

impl StudyConfig {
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
        if self.executed == 0 {
            return bad("executed (T_a) must be at least 1");
        }
        if self.draws == 0 {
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
            let dp = recipe.config(PolicyClass::Diffusion, None);
            let act = recipe.config(PolicyClass::Act, None);
            assert_eq!(dp.image_crop, act.image_crop);
            assert_eq!(dp.steps, act.steps);
            assert_eq!(dp.epochs, act.epochs);
            assert_eq!(dp.lr, act.lr);
            assert_eq!(dp.policy.encoder_width, act.policy.encoder_width);
            assert_eq!(dp.policy.encoder_pooling, act.policy.encoder_pooling);
            assert_ne!(dp.policy.model, act.policy.model);
        }
        assert_eq!(
            Recipe::Sim.config(PolicyClass::Diffusion, None).steps,
            Some(SIM_STEPS)
        );
        assert_eq!(
            Recipe::Tiny.config(PolicyClass::Act, Some(30)).steps,
            Some(30)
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
                executed: 0,
                ..Default::default()
            },
            StudyConfig {
                draws: 0,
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
            executed: 8,
            ..Default::default()
        };
        assert!(!other.same_study(&StudyConfig::default()));
        let sampled = StudyConfig {
            draws: 8,
            ..Default::default()
        };
        assert!(!sampled.same_study(&StudyConfig::default()));
        // A plan written before `draws` reads as one draw.
        let mut json = serde_json::to_value(StudyConfig::default()).unwrap();
        json.as_object_mut().unwrap().remove("draws");
        let old: StudyConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.draws, 1);
    }
}
