//! Episodes on the simulated robot as an evaluation plans them: trials of a task in scenes
//! the protocol draws (§V-A: objects reset ±2 cm / ±5°, the start within 10 cm / ±15°), or
//! replays of recorded sessions in their own scenes from their own starts; and the
//! simulated robot each one runs on. `mumi deploy sim` (and a study) plans with these and
//! picks the chunk source.

use mumi_sim::{RigConfig, SceneSpec, SimRobotConfig, Task};
use mumi_training::RunInfo;

use crate::config::RobotConfig;
use crate::episode::{DeployEvent, EpisodeSummary, run_simulated};
use crate::error::Error;
use crate::robot::SimBackend;
use crate::source::{ChunkSource, ReplaySession};

/// Where an episode runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Setting {
    /// A trial of a task: the scene drawn by the protocol from the episode's seed.
    Trial(Task),
    /// A recorded session's scene.
    Scene(Box<SceneSpec>),
}

/// One episode to run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedEpisode {
    /// Its scene.
    pub setting: Setting,
    /// The task its success is judged by.
    pub task: Task,
    /// Its seed (scene draw, start, actuation error, the policy's noise).
    pub seed: u64,
    /// The replayed session, for a replay.
    pub replay: Option<String>,
}

/// `n` trials of `task`, seeds `seed`, `seed + 1`, ….
pub fn plan_trials(task: Task, n: usize, seed: u64) -> Vec<PlannedEpisode> {
    (0..n)
        .map(|i| PlannedEpisode {
            setting: Setting::Trial(task),
            task,
            seed: seed + i as u64,
            replay: None,
        })
        .collect()
}

/// Each session replayed `repeat` times in its recorded scene (a session that records none:
/// in a trial of its task, with a warning), judged by `task` when given (its own otherwise),
/// seeds counting up from `seed`.
pub fn plan_replays(
    sessions: &[ReplaySession],
    task: Option<Task>,
    repeat: usize,
    seed: u64,
) -> Vec<PlannedEpisode> {
    let mut planned = Vec::with_capacity(sessions.len() * repeat);
    for (k, s) in sessions.iter().enumerate() {
        for r in 0..repeat {
            let setting = match &s.scene {
                Some(scene) => Setting::Scene(Box::new(scene.clone())),
                None => {
                    tracing::warn!(
                        "session {} records no scene: replayed in a trial of {}",
                        s.id,
                        s.task
                    );
                    Setting::Trial(s.task)
                }
            };
            planned.push(PlannedEpisode {
                setting,
                task: task.unwrap_or(s.task),
                seed: seed + (k * repeat + r) as u64,
                replay: Some(s.id.clone()),
            });
        }
    }
    planned
}

/// How planned episodes run on the simulated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct SimEpisodes {
    /// Episode time limit, s (a replay also ends 3 s after its demonstration).
    pub max_s: f64,
    /// Start randomisation radius, m; `None`: the protocol's for a trial
    /// ([`SimRobotConfig::default`], 10 cm), 0 for a replay, which starts where its
    /// demonstration did.
    pub start_jitter_m: Option<f64>,
    /// Start heading randomisation, rad; `None` as for the radius (±15° for a trial).
    pub start_jitter_rad: Option<f64>,
}

impl SimEpisodes {
    /// The simulated robot of `ep` with the robot config's actuation delay (its dispatch
    /// latency) and image age (its input latency), and the episode's time limit;
    /// `replay_duration_s` is the replayed demonstration's length.
    pub fn robot(
        &self,
        ep: &PlannedEpisode,
        rig: &RigConfig,
        cfg: &RobotConfig,
        replay_duration_s: Option<f64>,
    ) -> Result<(SimBackend, f64), Error> {
        let max_s = replay_duration_s.map_or(self.max_s, |d| self.max_s.min(d + 3.0));
        let trial = SimRobotConfig::default();
        let (jitter_m, jitter_rad) = match replay_duration_s {
            Some(_) => (0.0, 0.0),
            None => (trial.start_jitter_m, trial.start_jitter_rad),
        };
        let sim_cfg = SimRobotConfig {
            actuation_delay_s: cfg.latency.dispatch_s,
            time_limit_s: max_s,
            start_jitter_m: self.start_jitter_m.unwrap_or(jitter_m),
            start_jitter_rad: self.start_jitter_rad.unwrap_or(jitter_rad),
            ..trial
        };
        let input_s = cfg.latency.input_s;
        let robot = match &ep.setting {
            Setting::Trial(task) => SimBackend::trial(*task, ep.seed, rig, &sim_cfg, input_s)?,
            Setting::Scene(scene) => SimBackend::in_scene(scene, ep.seed, rig, &sim_cfg, input_s)?,
        };
        Ok((robot, max_s))
    }

    /// `ep` run in simulated time: its robot ([`robot`](Self::robot)), `source` reseeded
    /// from the episode's seed, the loop closed until success or the time limit.
    pub fn run_simulated(
        &self,
        ep: &PlannedEpisode,
        rig: &RigConfig,
        cfg: &RobotConfig,
        source: &mut dyn ChunkSource,
        replay_duration_s: Option<f64>,
        observe: &mut dyn FnMut(&DeployEvent),
    ) -> Result<EpisodeSummary, Error> {
        let (mut robot, max_s) = self.robot(ep, rig, cfg, replay_duration_s)?;
        source.reset(ep.seed);
        run_simulated(&mut robot, source, cfg, max_s, observe)
    }
}

/// The simulated rig a run's policy sees: the default rig at the camera size the run was
/// trained at (its images are resized the same way then), through the lenses its sessions
/// were recorded with when the run knows them (a wide hand camera stays wide).
pub fn rig_of_run(info: &RunInfo) -> RigConfig {
    rig_seeing(info.data.camera_px, info.data.focal_length_px)
}

/// The default rig at `camera_px` (width × height, px) with the chest and hand cameras'
/// horizontal focal lengths `focal_length_px` (px at that width); the default's where
/// either is unknown.
fn rig_seeing(camera_px: Option<[u32; 2]>, focal_length_px: Option<[f64; 2]>) -> RigConfig {
    let mut rig = RigConfig::default();
    if let Some([w, h]) = camera_px {
        rig.width = w;
        rig.height = h;
        if let Some([chest, hand]) = focal_length_px
            && [chest, hand].iter().all(|f| f.is_finite() && *f > 0.0)
        {
            let at_640 = 640.0 / f64::from(w.max(1));
            rig.fx_at_640 = chest * at_640;
            rig.hand_fx_at_640 = hand * at_640;
        }
    }
    rig
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_sees_through_the_lenses_its_sessions_were_recorded_with() {
        // Focal lengths at 320 px wide are twice as long at the rig's 640.
        let wide_hand = rig_seeing(Some([320, 200]), Some([190.0, 92.4]));
        assert_eq!((wide_hand.width, wide_hand.height), (320, 200));
        assert_eq!(wide_hand.fx_at_640, 380.0);
        assert!((wide_hand.hand_fx_at_640 - 184.8).abs() < 1e-9);
        // Without the lenses (a run trained before they were recorded), the default rig's.
        let default = RigConfig::default();
        let old = rig_seeing(Some([320, 200]), None);
        assert_eq!(
            (old.fx_at_640, old.hand_fx_at_640),
            (default.fx_at_640, default.hand_fx_at_640)
        );
        assert_eq!(rig_seeing(None, Some([190.0, 92.4])), default);
    }

    #[test]
    fn trials_count_seeds_up_and_replays_repeat_each_session() {
        let t = plan_trials(Task::TurnOffTheLight, 3, 1000);
        let seeds: Vec<u64> = t.iter().map(|e| e.seed).collect();
        assert_eq!(seeds, [1000, 1001, 1002]);
        assert!(
            t.iter()
                .all(|e| e.setting == Setting::Trial(Task::TurnOffTheLight))
        );
        let sessions = [
            ReplaySession {
                id: "a".into(),
                task: Task::BookPlacement,
                scene: None,
            },
            ReplaySession {
                id: "b".into(),
                task: Task::TeaBagPlacement,
                scene: None,
            },
        ];
        let r = plan_replays(&sessions, None, 2, 7);
        let got: Vec<(&str, u64, Task)> = r
            .iter()
            .map(|e| (e.replay.as_deref().unwrap_or(""), e.seed, e.task))
            .collect();
        assert_eq!(
            got,
            [
                ("a", 7, Task::BookPlacement),
                ("a", 8, Task::BookPlacement),
                ("b", 9, Task::TeaBagPlacement),
                ("b", 10, Task::TeaBagPlacement),
            ]
        );
        // Without a recorded scene a replay runs in a trial of its task.
        assert_eq!(r[0].setting, Setting::Trial(Task::BookPlacement));
    }
}
