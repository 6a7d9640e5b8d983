//! Where chunks come from: a trained policy, or the replay of a catalog session's own labels
//! (to test the executor apart from learning, and the paper's open-loop replay check).

use std::path::Path;
use std::time::Instant;

use mumi_catalog::{At, Catalog};
use mumi_labeling::{Action, DIM, HORIZON, State};
use mumi_training::{Observation, Policy};

use crate::error::Error;

/// What a chunk source sees.
#[derive(Debug, Clone)]
pub struct Obs {
    /// Episode time of the observation, s.
    pub t_s: f64,
    /// `s_t`.
    pub state: State,
    /// `Δs_{t-1}`.
    pub delta_state: Action,
    /// Chest and hand JPEGs (when the source needs them).
    pub images: Option<[Vec<u8>; 2]>,
}

/// A chunk source.
pub trait ChunkSource: Send {
    /// Whether observations must carry images.
    fn needs_images(&self) -> bool;
    /// `T_p` actions for an observation, and the network time it took (or is set to
    /// take), s.
    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error>;
}

/// A trained run.
pub struct LearnedPolicy {
    policy: Policy,
    latency_s: Option<f64>,
}

impl LearnedPolicy {
    /// Wraps a loaded policy; `latency_s` replaces the measured network time when set (to
    /// study latency on a fast machine).
    pub fn new(policy: Policy, latency_s: Option<f64>) -> Self {
        Self { policy, latency_s }
    }
}

impl ChunkSource for LearnedPolicy {
    fn needs_images(&self) -> bool {
        true
    }

    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        let Some([chest, hand]) = &obs.images else {
            return Err(Error::Robot {
                reason: "the learned policy needs images; the robot gave none".into(),
            });
        };
        let t = Instant::now();
        let p = self.policy.predict(&Observation {
            chest_jpeg: chest,
            hand_jpeg: hand,
            state: obs.state,
            delta_state: obs.delta_state,
        })?;
        let measured = t.elapsed().as_secs_f64();
        Ok((p.actions, self.latency_s.unwrap_or(measured)))
    }
}

/// A session's own actions served as chunks by time: the chunk for an observation at `t` is
/// actions `round(t / dt) …` of the session, after a set delay. Stalls (never answers) when
/// asked to, for watchdog tests.
pub struct ReplayPolicy {
    actions: Vec<Action>,
    dt_s: f64,
    delay_s: f64,
    stall_after_s: Option<f64>,
    name: String,
}

impl ReplayPolicy {
    /// Replays `actions` (one per `dt_s`) with network delay `delay_s`.
    pub fn new(name: &str, actions: Vec<Action>, dt_s: f64, delay_s: f64) -> Self {
        Self {
            actions,
            dt_s,
            delay_s,
            stall_after_s: None,
            name: name.into(),
        }
    }

    /// The actions of session `session` in label set `label_set`, as `snapshot` (or the
    /// newest version) pins them.
    pub fn from_catalog(
        catalog: &Path,
        label_set: &str,
        snapshot: Option<&str>,
        session: &str,
        delay_s: f64,
    ) -> Result<Self, Error> {
        let cat = Catalog::open_existing(catalog)?;
        let at = snapshot.map_or(At::Latest, |s| At::Snapshot(s.to_owned()));
        let df = cat.labels(&at, label_set)?;
        let bad = |reason: String| Error::Replay {
            session: session.into(),
            reason,
        };
        let ids = df
            .column("session_id")
            .and_then(|c| c.str().cloned())
            .map_err(|e| bad(e.to_string()))?;
        let acts = df
            .column("action")
            .and_then(|c| c.list().cloned())
            .map_err(|e| bad(e.to_string()))?;
        let valid = df
            .column("valid")
            .and_then(|c| c.bool().cloned())
            .map_err(|e| bad(e.to_string()))?;
        let mut actions = Vec::new();
        for i in 0..df.height() {
            if ids.get(i) != Some(session) || valid.get(i) != Some(true) {
                continue;
            }
            let row: Vec<f64> = acts
                .get_as_series(i)
                .and_then(|s| {
                    s.f64()
                        .ok()
                        .map(|c| c.iter().map(|v| v.unwrap_or(0.0)).collect())
                })
                .unwrap_or_default();
            if row.len() != DIM {
                return Err(bad(format!("label row {i} has {} numbers", row.len())));
            }
            actions.extend(Action::from_slice(&row));
        }
        if actions.is_empty() {
            return Err(bad(format!(
                "no valid labels in label set {label_set:?} (sessions are named by id: `mumi catalog ls`)"
            )));
        }
        Ok(Self::new(session, actions, mumi_labeling::DT_S, delay_s))
    }

    /// Never answers after `t_s` (a stalled policy).
    pub fn stall_after(mut self, t_s: f64) -> Self {
        self.stall_after_s = Some(t_s);
        self
    }

    /// When a request at `t_s` is answered: `None` for a stall.
    pub fn answers(&self, t_s: f64) -> bool {
        self.stall_after_s.is_none_or(|s| t_s < s)
    }

    /// The session replayed.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The replayed session's length, s.
    pub fn duration_s(&self) -> f64 {
        self.actions.len() as f64 * self.dt_s
    }
}

impl ChunkSource for ReplayPolicy {
    fn needs_images(&self) -> bool {
        false
    }

    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        if !self.answers(obs.t_s) {
            return Ok((Vec::new(), f64::INFINITY));
        }
        let k = (obs.t_s / self.dt_s).round().max(0.0) as usize;
        let hold = Action::hold(obs.state.gripper);
        let chunk = (0..HORIZON)
            .map(|i| self.actions.get(k + i).copied().unwrap_or(hold))
            .collect();
        Ok((chunk, self.delay_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::Se2;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn replay_serves_chunks_by_time_and_pads_with_hold() {
        let acts: Vec<Action> = (0..20)
            .map(|i| Action {
                base: Se2::new(0.01 * i as f64, 0.0, 0.0),
                ..Action::hold(1.0)
            })
            .collect();
        let mut r = ReplayPolicy::new("s", acts, 0.1, 0.142);
        let obs = Obs {
            t_s: 0.5,
            state: State {
                base: Se2::identity(),
                hand_p_m: Vector3::zeros(),
                hand_q: UnitQuaternion::identity(),
                gripper: 0.3,
            },
            delta_state: Action::hold(0.3),
            images: None,
        };
        let (chunk, delay) = r.infer(&obs).unwrap();
        assert_eq!((chunk.len(), delay), (16, 0.142));
        assert!((chunk[0].base.x_m - 0.05).abs() < 1e-12);
        assert_eq!(chunk[15], Action::hold(0.3)); // index 20: past the end
        let mut r = r.stall_after(0.4);
        assert!(r.infer(&obs).unwrap().0.is_empty());
    }
}
