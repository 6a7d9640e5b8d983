//! The robot config: the executor's settings, the safety limits and the mount calibration
//! that maps chest-relative hand poses to arm targets. One TOML; every field optional with
//! the defaults below (the paper's where it gives them).

use std::path::Path;

use mumi_kinematics::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::matching::{Matching, MatchingWeights};

/// A rigid transform as stored in TOML: translation (m) and quaternion (w, x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation, m.
    pub xyz_m: [f64; 3],
    /// Rotation, (w, x, y, z).
    pub wxyz: [f64; 4],
}

impl Pose {
    /// The isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.wxyz;
        Isometry3::from_parts(
            Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }

    /// A pure translation.
    pub fn translation(xyz_m: [f64; 3]) -> Self {
        Self {
            xyz_m,
            wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// Safety limits (paper §III-E for the lateral filter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Largest lateral base command before clipping, m/s. Default 0.05.
    pub lateral_clip_mps: f64,
    /// Low-pass time constant of the lateral command, s. Default 0.2.
    pub lateral_tau_s: f64,
    /// Forward speed limit, m/s. Default 0.8.
    pub v_max_mps: f64,
    /// Yaw rate limit, rad/s. Default 1.5.
    pub omega_max_radps: f64,
    /// Forward acceleration limit, m/s². Default 1.0.
    pub accel_max_mps2: f64,
    /// Yaw acceleration limit, rad/s². Default 3.0.
    pub yaw_accel_max_radps2: f64,
    /// Hand target speed limit, m/s. Default 0.6.
    pub hand_speed_max_mps: f64,
    /// Hand target rotation rate limit, rad/s. Default 2.5.
    pub hand_rate_max_radps: f64,
    /// Hand target acceleration limit, m/s². Default 3.0.
    pub hand_accel_max_mps2: f64,
    /// Hand target rotation acceleration limit, rad/s². Default 12.0.
    pub hand_rot_accel_max_radps2: f64,
    /// Arm reach from its base, m (the Piper's). Default 0.627.
    pub reach_m: f64,
    /// With no valid waypoint or no fresh command for this long the base is brought to zero
    /// and the arm held, s. Default 0.2.
    pub watchdog_s: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            lateral_clip_mps: 0.05,
            lateral_tau_s: 0.2,
            v_max_mps: 0.8,
            omega_max_radps: 1.5,
            accel_max_mps2: 1.0,
            yaw_accel_max_radps2: 3.0,
            hand_speed_max_mps: 0.6,
            hand_rate_max_radps: 2.5,
            hand_accel_max_mps2: 3.0,
            hand_rot_accel_max_radps2: 12.0,
            reach_m: crate::piper::REACH_M,
            watchdog_s: 0.2,
        }
    }
}

/// Mount calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mount {
    /// `body camera ← arm base` (the chest camera's frame is the policy's hand frame).
    /// Default: the arm base 0.3 m below and 0.1 m ahead of the camera, axes aligned
    /// (ingest's `arm_base_in_chest_m`).
    pub chest_from_arm_base: Pose,
    /// `end effector ← wrist camera`. Default identity.
    pub ee_from_camera: Pose,
    /// Gripper stroke at aperture 1, m. Default 0.07.
    pub gripper_stroke_m: f64,
    /// `level body ← body camera`: the body camera's tilt in the level frame at its centre
    /// (x forward, y left, z up), which the global label's hand frame is. Default: the
    /// simulated robot's, optical axis forward pitched 15° down.
    pub level_from_chest: Pose,
}

impl Default for Mount {
    fn default() -> Self {
        let q = mumi_sim::motion::ChestMount::default()
            .body_from_chest()
            .rotation;
        Self {
            chest_from_arm_base: Pose::translation([0.0, 0.3, 0.1]),
            ee_from_camera: Pose::translation([0.0, 0.0, 0.0]),
            gripper_stroke_m: 0.07,
            level_from_chest: Pose {
                xyz_m: [0.0; 3],
                wxyz: [q.w, q.i, q.j, q.k],
            },
        }
    }
}

impl Mount {
    /// The arm target `arm base ← end effector` of a chest-relative hand camera pose.
    pub fn arm_target(&self, chest_from_hand: &Isometry3<f64>) -> Isometry3<f64> {
        self.chest_from_arm_base.isometry().inverse()
            * chest_from_hand
            * self.ee_from_camera.isometry().inverse()
    }

    /// The chest-relative hand camera pose of arm feedback `arm base ← end effector`.
    pub fn hand_of(&self, arm_base_from_ee: &Isometry3<f64>) -> Isometry3<f64> {
        self.chest_from_arm_base.isometry() * arm_base_from_ee * self.ee_from_camera.isometry()
    }
}

/// Gains of the base's waypoint tracking: feedforward between waypoints plus feedback on
/// the error to the waypoint the robot should be at (Kanayama's unicycle law).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tracking {
    /// Along-track error gain, 1/s. Default 2.0.
    pub k_x: f64,
    /// Cross-track error gain, 1/m². Default 8.0.
    pub k_y: f64,
    /// Heading error gain (scaled by speed), 1/m. Default 3.0.
    pub k_yaw: f64,
    /// Heading error gain at standstill, 1/s. Default 1.5.
    pub k_turn: f64,
    /// The arm's lag behind its target (a first-order time constant), s: the hand command
    /// leads the waypoint by this much of its velocity (feedforward), so a lagging arm is
    /// where the waypoints are rather than behind them. Default 0: no lead.
    pub arm_lag_s: f64,
}

impl Default for Tracking {
    fn default() -> Self {
        Self {
            k_x: 2.0,
            k_y: 8.0,
            k_yaw: 3.0,
            k_turn: 1.5,
            arm_lag_s: 0.0,
        }
    }
}

/// The parts of the end-to-end latency Δ = Δ_in + Δ_net + Δ_exe (§IV-D), s. Defaults: the
/// paper's robot, 33 ms image input, 87 ms network, 22 ms dispatch (Δ = 142 ms). The
/// simulated robot delays its images by `input_s` and its actuators by `dispatch_s`; a
/// replay, or a learned policy told to, takes `network_s` per chunk (a learned policy's own
/// measured time otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Latency {
    /// Image acquisition Δ_in, s. Default 0.033.
    pub input_s: f64,
    /// Network inference Δ_net, s. Default 0.087.
    pub network_s: f64,
    /// Command dispatch Δ_exe, s. Default 0.022.
    pub dispatch_s: f64,
}

impl Latency {
    /// The paper's robot's split (§IV-D).
    pub const PAPER: Latency = Latency {
        input_s: 0.033,
        network_s: 0.087,
        dispatch_s: 0.022,
    };

    /// Δ, s.
    pub fn total_s(&self) -> f64 {
        self.input_s + self.network_s + self.dispatch_s
    }

    /// This split's input and dispatch with the network taking the rest of `total_s`
    /// (none when the two alone exceed it). A total that is negative or not finite is an
    /// error naming it.
    pub fn with_total_s(self, total_s: f64) -> Result<Self, Error> {
        if !total_s.is_finite() || total_s < 0.0 {
            return Err(Error::Latency { total_s });
        }
        Ok(Self {
            network_s: (total_s - self.input_s - self.dispatch_s).max(0.0),
            ..self
        })
    }
}

impl Default for Latency {
    fn default() -> Self {
        Self::PAPER
    }
}

/// Everything the executor and the robot backends are set with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Control rate, Hz (the labels' 10 Hz). Default 10.
    pub control_hz: f64,
    /// Waypoints executed per chunk before the next one is due, `T_a`. Default 8.
    pub executed: usize,
    /// How a new chunk is spliced in. Default state.
    pub matching: Matching,
    /// Weights of eq. 6. Default (1.0, 1.0, 0.2, 0.1), 0.5 m turning radius.
    pub weights: MatchingWeights,
    /// A splice whose first base waypoint lies more than this behind the current pose
    /// along the heading counts as a backward correction, m. Default 0.005.
    pub backward_tolerance_m: f64,
    /// Base tracking gains.
    pub tracking: Tracking,
    /// Safety limits.
    pub limits: Limits,
    /// Mount calibration.
    pub mount: Mount,
    /// The latency split. Default [`Latency::PAPER`].
    pub latency: Latency,
    /// Where a chunk's hand waypoints start from. Default measured.
    pub hand_anchor: HandAnchor,
    /// Where a chunk's base waypoints start from. Default measured.
    pub base_anchor: BaseAnchor,
    /// The share of a policy's draws the coherent consensus keeps, those nearest the plan
    /// executing (`--consensus coherent`; see `coherent_chunk`), rounded up, at least one.
    /// Default 0.5.
    pub coherent_keep: f64,
    /// When set, the coherent consensus keeps instead the draws whose gripper target stays
    /// within this band (of the aperture's `[0, 1]`) of the plan's at every step they share,
    /// every draw when none does: the gripper is the part of a chunk whose phase cannot be
    /// taken back (a release, the opening that starts the retreat from a pressed switch),
    /// while draws that agree on it and differ in where the hand goes are all averaged.
    /// Measured on the household (BENCHMARKS.md, band 0.2): 8 % of 50 and 12 presses, as the
    /// plain mean; the draws that stop the press short differ from the plan in where the
    /// hand goes, not in the gripper, and the nearest half (`coherent_keep`) presses 26
    /// times. Default none.
    pub coherent_gripper_band: Option<f64>,
    /// The temporal ensemble's weight of the plan (ACT's temporal ensembling, Zhao et al.
    /// 2023, over the asynchronous splices): where a new chunk and the plan left overlap,
    /// each waypoint is this much the plan's and the rest the new chunk's (base x, y and
    /// heading, hand position and rotation, gripper), so every executed waypoint is an
    /// exponentially weighted mean of all the chunks that predicted it, the newest weighted
    /// most. In `[0, 1)`; 0 (the default): a new chunk replaces the plan.
    pub plan_weight: f64,
}

/// Where a chunk's base waypoints are rolled out from (its base actions are SE(2)
/// increments).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaseAnchor {
    /// The odometry pose at the observation (the policy's input state): the increments
    /// move the base from where it is.
    #[default]
    Measured,
    /// The waypoint the base was to be at when the observation was taken (the executing
    /// plan's reference; the measured pose when nothing was executing). A base lags its
    /// waypoints (the simulated one by its 0.1 s velocity time constant and its
    /// acceleration limits), and increments rolled from the lagging pose give that lag up
    /// at every splice. From the reference the plan stays continuous across splices and
    /// the tracking law catches the lag up. The policy still observes the measured pose.
    /// Measured twice on the book (BENCHMARKS.md), below the measured anchor both times:
    /// 14 % of 50 against 20 % on the plain network (not separated; its turn to table B is
    /// short in the policy's plan), and 14 % against 38 % (exact McNemar p = 0.017) on the
    /// past-motion dropout network with the target hand anchor.
    Reference,
}

/// Where a chunk's hand waypoints are rolled out from (its actions are increments).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HandAnchor {
    /// The measured hand pose at the observation (the policy's input state): the policy's
    /// increments move the hand from where it is.
    #[default]
    Measured,
    /// The hand target the arm was commanded when the chunk's observation was taken. An arm
    /// lags its target (the simulated one by a 0.15 s time constant), and increments added
    /// to the lagging measured pose fall short at every splice; from the target the hand
    /// trajectory stays continuous across splices, but a policy that servos on the measured
    /// pose overshoots (BENCHMARKS.md: the tea network's systematic miss goes, the light
    /// network falls from 6 to 1 of 10).
    Commanded,
    /// The hand target, for the policy too: the state the policy observes carries the hand
    /// target last commanded (a position-controlled arm reporting its setpoint), and chunks
    /// are rolled out from it, so the policy's input and the increments' origin are one
    /// pose, continuous across splices, as in the demonstrations. The images still show
    /// the arm where it is.
    Target,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            control_hz: 10.0,
            executed: mumi_labeling::EXECUTED,
            matching: Matching::State,
            weights: MatchingWeights::default(),
            backward_tolerance_m: 0.005,
            tracking: Tracking::default(),
            limits: Limits::default(),
            mount: Mount::default(),
            latency: Latency::PAPER,
            hand_anchor: HandAnchor::default(),
            base_anchor: BaseAnchor::default(),
            coherent_keep: 0.5,
            coherent_gripper_band: None,
            plan_weight: 0.0,
        }
    }
}

impl RobotConfig {
    /// Reads a TOML; unknown fields are errors naming them.
    pub fn from_file(path: &Path) -> Result<Self, Error> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })?;
        let cfg: Self = toml::from_str(&text).map_err(|e| Error::Config {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        if !(0.0..1.0).contains(&cfg.plan_weight) {
            return Err(Error::Config {
                path: path.to_path_buf(),
                reason: format!("plan_weight {} is not in [0, 1)", cfg.plan_weight),
            });
        }
        Ok(cfg)
    }

    /// The control period, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.control_hz
    }

    /// Refuses actions labelled on a grid of `grid_period_s` when the robot is controlled at
    /// another period: each action is one grid step, so the robot would run them too fast
    /// or too slow. Equal within 0.1 %.
    pub fn check_grid_period(&self, grid_period_s: f64) -> Result<(), Error> {
        if (grid_period_s - self.dt_s()).abs() <= 1e-3 * self.dt_s() {
            return Ok(());
        }
        Err(Error::GridPeriod {
            labels_s: grid_period_s,
            control_s: self.dt_s(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_on_another_grid_than_the_control_period_are_refused() {
        let cfg = RobotConfig::default();
        assert!(cfg.check_grid_period(0.1).is_ok());
        assert!(cfg.check_grid_period(0.10005).is_ok());
        let err = cfg.check_grid_period(0.05).unwrap_err().to_string();
        assert!(err.contains("control_hz = 20"), "{err}");
    }

    #[test]
    fn a_total_latency_keeps_the_input_and_dispatch_and_gives_the_network_the_rest() {
        let l = Latency::PAPER;
        assert!((l.total_s() - 0.142).abs() < 1e-12);
        let l71 = l.with_total_s(0.071).unwrap();
        assert!((l71.network_s - 0.016).abs() < 1e-12 && l71.input_s == 0.033);
        assert_eq!(l.with_total_s(0.01).unwrap().network_s, 0.0);
        for bad in [-0.001, f64::NAN, f64::INFINITY] {
            let e = l.with_total_s(bad).unwrap_err().to_string();
            assert!(e.contains("latency"), "{e}");
        }
        // A robot config without a latency table gets the paper's.
        let cfg: RobotConfig = toml::from_str("control_hz = 10.0").unwrap();
        assert_eq!(cfg.latency, Latency::PAPER);
        let cfg: RobotConfig = toml::from_str("[latency]\nnetwork_s = 0.012").unwrap();
        assert!((cfg.latency.total_s() - 0.067).abs() < 1e-12);
    }

    #[test]
    fn mount_maps_there_and_back() {
        let m = Mount {
            chest_from_arm_base: Pose {
                xyz_m: [0.05, 0.3, 0.1],
                wxyz: [0.9, 0.1, 0.0, 0.42],
            },
            ee_from_camera: Pose::translation([0.0, -0.06, 0.03]),
            gripper_stroke_m: 0.07,
            ..Mount::default()
        };
        let hand = Isometry3::from_parts(
            Translation3::new(0.2, 0.25, 0.5),
            UnitQuaternion::from_euler_angles(0.2, 0.3, -0.4),
        );
        let back = m.hand_of(&m.arm_target(&hand));
        assert!((back.translation.vector - hand.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&hand.rotation) < 1e-12);
    }

    #[test]
    fn toml_overrides_and_names_unknown_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("robot.toml");
        std::fs::write(&p, "matching = \"time\"\n[limits]\nv_max_mps = 0.5\n").unwrap();
        let c = RobotConfig::from_file(&p).unwrap();
        assert_eq!(c.matching, Matching::Time);
        assert_eq!(c.limits.v_max_mps, 0.5);
        assert_eq!(c.limits.reach_m, 0.627);
        std::fs::write(&p, "[limits]\nv_max = 0.5\n").unwrap();
        let e = RobotConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("v_max") && e.contains("robot.toml"), "{e}");
    }
}
