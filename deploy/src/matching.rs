//! State matching (paper §IV-D, eq. 6): where in a new chunk the robot already is.
//!
//! A chunk predicted from the observation at `t_obs` arrives `Δ` later, when the robot has
//! moved on. Rolling the chunk forward from the observation-time state with the labeling
//! codec gives its states `ŝ_0 = s_obs, ŝ_1 … ŝ_H`; the current state `s_now` (odometry and
//! proprioception) is matched to
//!
//! ```text
//! i* = argmin_i  w_b d²_SE2(ŝ_i, s_now) + w_t ‖p̂_i − p_now‖² + w_r d²_SO3(q̂_i, q_now) + w_g (ĝ_i − g_now)²
//! ```
//!
//! (heading folded into length by a turning radius), the waypoints before it are dropped and
//! execution resumes with action `i*`. `time` drops `round(elapsed / dt)` waypoints as UMI
//! and LeRobot do; `none` executes from the start.

use mumi_kinematics::{d_se2, d_so3};
use mumi_labeling::State;
use serde::{Deserialize, Serialize};

/// How a new chunk is spliced in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Matching {
    /// Eq. 6 against the current state (the paper's).
    State,
    /// By the time elapsed since the observation.
    Time,
    /// From the chunk's first action.
    None,
}

impl Matching {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::State => "state",
            Self::Time => "time",
            Self::None => "none",
        }
    }
}

/// The weights of eq. 6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatchingWeights {
    /// Base, on d²_SE2 (m²). Default 1.0.
    pub base: f64,
    /// Hand translation (m²). Default 1.0.
    pub translation: f64,
    /// Hand rotation (rad²). Default 0.2.
    pub rotation: f64,
    /// Gripper. Default 0.1.
    pub gripper: f64,
    /// Turning radius folding heading into length in d_SE2, m. Default 0.5.
    pub turning_radius_m: f64,
}

impl Default for MatchingWeights {
    fn default() -> Self {
        Self {
            base: 1.0,
            translation: 1.0,
            rotation: 0.2,
            gripper: 0.1,
            turning_radius_m: 0.5,
        }
    }
}

impl MatchingWeights {
    /// The cost of eq. 6 between a chunk state and the current one.
    pub fn cost(&self, a: &State, b: &State) -> f64 {
        self.base * d_se2(&a.base, &b.base, self.turning_radius_m).powi(2)
            + self.translation * (a.hand_p_m - b.hand_p_m).norm_squared()
            + self.rotation * d_so3(&a.hand_q, &b.hand_q).powi(2)
            + self.gripper * (a.gripper - b.gripper).powi(2)
    }
}

/// `i*` for a chunk's rolled-out states `ŝ_0 … ŝ_H` (`ŝ_0` the observation-time state): the
/// index of the first action to execute, in `0..H`.
pub fn match_index(
    mode: Matching,
    rolled: &[State],
    current: &State,
    elapsed_s: f64,
    dt_s: f64,
    weights: &MatchingWeights,
) -> usize {
    let last = rolled.len().saturating_sub(2);
    match mode {
        Matching::None => 0,
        Matching::Time => ((elapsed_s / dt_s).round().max(0.0) as usize).min(last),
        Matching::State => rolled[..=last]
            .iter()
            .enumerate()
            .map(|(i, s)| (i, weights.cost(s, current)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(i, _)| i),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::Se2;
    use mumi_labeling::{Action, decode};
    use nalgebra::{UnitQuaternion, Vector3};

    fn start() -> State {
        State {
            base: Se2::identity(),
            hand_p_m: Vector3::new(0.2, 0.3, 0.5),
            hand_q: UnitQuaternion::identity(),
            gripper: 1.0,
        }
    }

    /// A straight 0.3 m/s chunk: 3 cm per step.
    fn rolled() -> Vec<State> {
        let a = Action {
            base: Se2::new(0.03, 0.0, 0.0),
            ..Action::hold(1.0)
        };
        let s0 = start();
        std::iter::once(s0).chain(decode(&s0, &[a; 16])).collect()
    }

    #[test]
    fn state_matching_finds_where_the_robot_is() {
        let r = rolled();
        let w = MatchingWeights::default();
        // The robot moved 142 ms at 0.3 m/s: 4.26 cm, nearest ŝ_1 (3 cm).
        let mut now = start();
        now.base = Se2::new(0.0426, 0.0, 0.0);
        assert_eq!(match_index(Matching::State, &r, &now, 0.142, 0.1, &w), 1);
        now.base = Se2::new(0.076, 0.0, 0.0);
        assert_eq!(match_index(Matching::State, &r, &now, 0.142, 0.1, &w), 3);
        // Time: round(0.142 / 0.1) = 1 regardless of where the robot is.
        assert_eq!(match_index(Matching::Time, &r, &now, 0.142, 0.1, &w), 1);
        assert_eq!(match_index(Matching::Time, &r, &now, 10.0, 0.1, &w), 15);
        assert_eq!(match_index(Matching::None, &r, &now, 0.142, 0.1, &w), 0);
    }

    #[test]
    fn heading_and_gripper_count() {
        let w = MatchingWeights::default();
        let (a, mut b) = (start(), start());
        b.base = Se2::new(0.0, 0.0, 0.2);
        // 0.2 rad at a 0.5 m radius = 0.1 m: cost 0.01.
        assert!((w.cost(&a, &b) - 0.01).abs() < 1e-12);
        b = start();
        b.gripper = 0.0;
        assert!((w.cost(&a, &b) - 0.1).abs() < 1e-12);
    }
}
