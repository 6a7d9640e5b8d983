//! The paper's open-loop replay check (§V-B): a straight trajectory replayed without any
//! feedback — the base commanded the demonstration's velocities, the arm its chest-relative
//! targets — many times on the simulated robot, each time with the episode's own actuation
//! errors; where the end effector lands scatters along the path (X, the speed gain) and
//! across it (Y, the heading drift of unequal wheels). The paper's robot: X RMS < 2 cm,
//! Y RMS ≈ 4 cm over 2 m.

use mumi_kinematics::{Isometry3, Translation3, UnitQuaternion, Vector3};
use mumi_sim::motion::min_jerk;
use mumi_sim::{RigConfig, RobotCommand, SimRobot, SimRobotConfig, Task};
use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::robot::SIM_STEP_S;

/// What to replay: a straight walk of `distance_m` in `duration_s` (minimum jerk), then the
/// hand reaching out and down to land, held for `settle_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopSpec {
    /// Replays.
    pub trials: usize,
    /// Length of the straight trajectory, m. Default 2.
    pub distance_m: f64,
    /// Its duration, s. Default 8 (0.25 m/s on average).
    pub duration_s: f64,
    /// Time the hand takes to land after the walk, and is then held, s. Default 1.
    pub settle_s: f64,
    /// Seed of the first replay (then +1 each).
    pub seed: u64,
}

impl Default for OpenLoopSpec {
    fn default() -> Self {
        Self {
            trials: 20,
            distance_m: 2.0,
            duration_s: 8.0,
            settle_s: 1.0,
            seed: 0,
        }
    }
}

/// The landing scatter of the replays, in the start's frame (X along the path, Y left).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopReport {
    /// What was replayed.
    pub spec: OpenLoopSpec,
    /// Where each replay's fingertip point landed, (X, Y) m, in the start's frame.
    pub landings_m: Vec<[f64; 2]>,
    /// RMS about the mean landing point along the path, m.
    pub x_rms_m: f64,
    /// RMS about the mean landing point across the path, m.
    pub y_rms_m: f64,
    /// Mean landing point minus where the commands would put it without actuation error, m.
    pub bias_m: [f64; 2],
}

/// Replays `spec` open loop on the simulated robot with `cfg`'s actuation errors (the start
/// not randomised: every replay starts from the same pose).
pub fn open_loop_scatter(
    spec: &OpenLoopSpec,
    rig: &RigConfig,
    cfg: &SimRobotConfig,
) -> Result<OpenLoopReport, Error> {
    let cfg = SimRobotConfig {
        start_jitter_m: 0.0,
        start_jitter_rad: 0.0,
        time_limit_s: f64::INFINITY,
        ..cfg.clone()
    };
    let exact = cfg.clone().without_actuation_error();
    let nominal = land(spec, spec.seed, rig, &exact)?;
    let landings_m: Vec<[f64; 2]> = (0..spec.trials)
        .map(|k| land(spec, spec.seed + k as u64, rig, &cfg))
        .collect::<Result<_, _>>()?;
    let n = landings_m.len().max(1) as f64;
    let mean = [0, 1].map(|i| landings_m.iter().map(|p| p[i]).sum::<f64>() / n);
    let rms = |i: usize| {
        (landings_m
            .iter()
            .map(|p| (p[i] - mean[i]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    Ok(OpenLoopReport {
        spec: *spec,
        x_rms_m: rms(0),
        y_rms_m: rms(1),
        bias_m: [mean[0] - nominal[0], mean[1] - nominal[1]],
        landings_m,
    })
}

/// One replay: where the fingertip point lands, in the start's frame.
fn land(
    spec: &OpenLoopSpec,
    seed: u64,
    rig: &RigConfig,
    cfg: &SimRobotConfig,
) -> Result<[f64; 2], Error> {
    let mut robot = SimRobot::trial(Task::TurnOffTheLight, seed, rig, cfg)?;
    let start = robot.base();
    let carry = robot.chest_from_hand();
    // Reaching out and down in front of the body.
    let reach = Isometry3::from_parts(
        Translation3::from(carry.translation.vector + Vector3::new(0.0, 0.2, 0.25)),
        carry.rotation * UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0),
    );
    let dt = 0.1;
    let ticks = ((spec.duration_s + 2.0 * spec.settle_s) / dt).round() as usize;
    let along = |t: f64| spec.distance_m * min_jerk(t / spec.duration_s);
    for k in 0..ticks {
        let t = k as f64 * dt;
        let v_mps = (along(t + dt) - along(t)) / dt;
        let s = ((t - spec.duration_s) / spec.settle_s).clamp(0.0, 1.0);
        let hand = mumi_kinematics::interpolate(&carry, &reach, min_jerk(s));
        robot.command(RobotCommand {
            v_mps,
            omega_radps: 0.0,
            chest_from_hand: hand,
            gripper: 1.0,
        });
        let n = (dt / SIM_STEP_S).round() as usize;
        for _ in 0..n {
            robot.step(dt / n as f64);
        }
    }
    let grip = robot.grip_point_m();
    let local = start.inverse().transform_point(grip.xy());
    Ok([local.x, local.y])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_loop_replays_scatter_as_the_papers_robot_and_land_where_commanded_without_error() {
        let spec = OpenLoopSpec::default();
        let rig = RigConfig::default();
        let r = open_loop_scatter(&spec, &rig, &SimRobotConfig::default()).unwrap();
        assert_eq!(r.landings_m.len(), 20);
        // The paper: X RMS below 2 cm, Y RMS about 4 cm, over 2 m.
        assert!(r.x_rms_m > 0.002 && r.x_rms_m < 0.02, "{r:?}");
        assert!(r.y_rms_m > 0.02 && r.y_rms_m < 0.06, "{r:?}");
        let exact = SimRobotConfig::default().without_actuation_error();
        let e = open_loop_scatter(&OpenLoopSpec { trials: 3, ..spec }, &rig, &exact).unwrap();
        assert!(e.x_rms_m < 1e-9 && e.y_rms_m < 1e-9, "{e:?}");
        // The walk is 2 m: the hand lands ~2 m on.
        assert!(e.landings_m[0][0] > 2.0, "{e:?}");
    }
}
