//! The action representation (paper §IV-A, eq. 7): one codec that labeling encodes with and
//! deployment decodes with.
//!
//! ```text
//! state  s_t = (x, y, θ | p_x, p_y, p_z | q_w, q_x, q_y, q_z | g)        11
//!              base SE(2) relative to the session's first frame; hand pose (chest-relative
//!              for the paper's variant); gripper aperture
//! action a_t = (Δx, Δy, Δθ | Δp_x, Δp_y, Δp_z | Δq_w, Δq_x, Δq_y, Δq_z | g)   11
//!              base increment in the base frame at t; hand translation increment (in the
//!              hand's parent frame); rotation increment with q_{t+1} = Δq ⊗ q_t, Δq_w ≥ 0;
//!              the gripper target
//! Δs_{t-1}   = the action that took s_{t-1} to s_t (one step of motion history)
//! ```

use mumi_kinematics::{Se2, hemisphere};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Dimensions of a state and of an action.
pub const DIM: usize = 11;

/// The name of each dimension of a state `s_t`, with its unit (base relative to the
/// session's first frame; hand in its parent frame; gripper aperture in `[0, 1]`).
pub const STATE_NAMES: [&str; DIM] = [
    "base_x_m",
    "base_y_m",
    "base_yaw_rad",
    "hand_x_m",
    "hand_y_m",
    "hand_z_m",
    "hand_qw",
    "hand_qx",
    "hand_qy",
    "hand_qz",
    "gripper",
];

/// The name of each dimension of an action `a_t` (and of `Δs_{t-1}`), with its unit (base
/// increment in the base frame at t; hand increments; the gripper target).
pub const ACTION_NAMES: [&str; DIM] = [
    "base_dx_m",
    "base_dy_m",
    "base_dyaw_rad",
    "hand_dx_m",
    "hand_dy_m",
    "hand_dz_m",
    "hand_dqw",
    "hand_dqx",
    "hand_dqy",
    "hand_dqz",
    "gripper_target",
];

/// A state `s_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Base pose relative to the session's first frame (x, y m; yaw rad).
    pub base: Se2,
    /// Hand position in its parent frame (the chest camera, or `W_c` for the global
    /// variant), m.
    pub hand_p_m: Vector3<f64>,
    /// Hand orientation in the same frame.
    pub hand_q: UnitQuaternion<f64>,
    /// Gripper aperture in `[0, 1]`.
    pub gripper: f64,
}

/// An action `a_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// Base increment in the base frame at t.
    pub base: Se2,
    /// Hand translation increment, m.
    pub dp_m: Vector3<f64>,
    /// Hand rotation increment, `q_{t+1} = dq ⊗ q_t`, `w ≥ 0`.
    pub dq: UnitQuaternion<f64>,
    /// Gripper aperture target.
    pub gripper: f64,
}

impl State {
    /// As 11 numbers.
    pub fn to_vec(&self) -> [f64; DIM] {
        pack(&self.base, &self.hand_p_m, &self.hand_q, self.gripper)
    }

    /// From 11 numbers (the quaternion is normalised; a zero one is the identity).
    pub fn from_slice(v: &[f64]) -> Option<Self> {
        let (base, hand_p_m, hand_q, gripper) = unpack(v)?;
        Some(Self {
            base,
            hand_p_m,
            hand_q,
            gripper,
        })
    }
}

/// States and actions share one layout: SE(2) (3), a vector (3), a quaternion w x y z (4), g.
fn pack(se2: &Se2, v: &Vector3<f64>, q: &UnitQuaternion<f64>, g: f64) -> [f64; DIM] {
    [
        se2.x_m,
        se2.y_m,
        se2.yaw_rad,
        v.x,
        v.y,
        v.z,
        q.w,
        q.i,
        q.j,
        q.k,
        g,
    ]
}

/// The parts of [`pack`]'s layout; the quaternion normalised (a zero one is the identity).
fn unpack(v: &[f64]) -> Option<(Se2, Vector3<f64>, UnitQuaternion<f64>, f64)> {
    if v.len() != DIM {
        return None;
    }
    Some((
        Se2::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
        unit(v[6], v[7], v[8], v[9]),
        v[10],
    ))
}

fn unit(w: f64, x: f64, y: f64, z: f64) -> UnitQuaternion<f64> {
    let q = Quaternion::new(w, x, y, z);
    if q.norm() > 1e-12 {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    }
}

impl Action {
    /// As 11 numbers.
    pub fn to_vec(&self) -> [f64; DIM] {
        pack(&self.base, &self.dp_m, &self.dq, self.gripper)
    }

    /// From 11 numbers, as a policy predicts them: the rotation increment is normalised
    /// and put on the `w ≥ 0` hemisphere.
    pub fn from_slice(v: &[f64]) -> Option<Self> {
        let (base, dp_m, dq, gripper) = unpack(v)?;
        Some(Self {
            base,
            dp_m,
            dq: hemisphere(dq),
            gripper,
        })
    }

    /// The action that holds still with the gripper at `gripper`.
    pub fn hold(gripper: f64) -> Self {
        Self {
            base: Se2::identity(),
            dp_m: Vector3::zeros(),
            dq: UnitQuaternion::identity(),
            gripper,
        }
    }
}

/// The action that takes `from` to `to`.
pub fn encode(from: &State, to: &State) -> Action {
    Action {
        base: from.base.between(&to.base),
        dp_m: to.hand_p_m - from.hand_p_m,
        dq: hemisphere(to.hand_q * from.hand_q.inverse()),
        gripper: to.gripper,
    }
}

/// The state an action leads to (pure kinematics).
pub fn step(from: &State, a: &Action) -> State {
    State {
        base: from.base * a.base,
        hand_p_m: from.hand_p_m + a.dp_m,
        hand_q: a.dq * from.hand_q,
        gripper: a.gripper,
    }
}

/// Integrates a chunk of actions from a state: the states after each action (as many as
/// actions).
pub fn decode(from: &State, actions: &[Action]) -> Vec<State> {
    let mut s = *from;
    actions
        .iter()
        .map(|a| {
            s = step(&s, a);
            s
        })
        .collect()
}

/// The actions of a trajectory: `a_t` takes `states[t]` to `states[t+1]`.
pub fn encode_trajectory(states: &[State]) -> Vec<Action> {
    states.windows(2).map(|w| encode(&w[0], &w[1])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn wiggly(n: usize) -> Vec<State> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.1;
                State {
                    base: Se2::new(
                        0.3 * t + 0.05 * (2.0 * t).sin(),
                        0.1 * t.sin(),
                        0.4 * (0.7 * t).sin() + 3.0 * (t / 9.0),
                    ),
                    hand_p_m: Vector3::new(
                        0.2 + 0.1 * t.sin(),
                        0.25 * (1.3 * t).cos(),
                        0.4 + 0.05 * t,
                    ),
                    hand_q: UnitQuaternion::from_euler_angles(
                        0.3 * t.sin(),
                        2.5 * (0.2 * t).sin(),
                        1.0 + 0.9 * t,
                    ),
                    gripper: (0.5 + 0.5 * (0.4 * t).sin()).clamp(0.0, 1.0),
                }
            })
            .collect()
    }

    fn assert_close(a: &State, b: &State, eps: f64) {
        assert_relative_eq!(a.base.x_m, b.base.x_m, epsilon = eps);
        assert_relative_eq!(a.base.y_m, b.base.y_m, epsilon = eps);
        assert!(mumi_kinematics::wrap_angle(a.base.yaw_rad - b.base.yaw_rad).abs() < eps);
        assert_relative_eq!(a.hand_p_m, b.hand_p_m, epsilon = eps);
        assert!(a.hand_q.angle_to(&b.hand_q) < eps);
        assert_relative_eq!(a.gripper, b.gripper, epsilon = eps);
    }

    #[test]
    fn encode_then_decode_reproduces_the_trajectory_f64() {
        let states = wiggly(400);
        let actions = encode_trajectory(&states);
        assert!(actions.iter().all(|a| a.dq.w >= 0.0));
        let decoded = decode(&states[0], &actions);
        for (d, s) in decoded.iter().zip(&states[1..]) {
            assert_close(d, s, 1e-9);
        }
    }

    #[test]
    fn round_trip_survives_f32_actions() {
        let states = wiggly(400);
        let actions: Vec<Action> = encode_trajectory(&states)
            .iter()
            .map(|a| {
                let v: Vec<f64> = a.to_vec().iter().map(|&x| f64::from(x as f32)).collect();
                Action::from_slice(&v).unwrap()
            })
            .collect();
        let decoded = decode(&states[0], &actions);
        for (d, s) in decoded.iter().zip(&states[1..]) {
            assert_close(d, s, 1e-4);
        }
    }

    #[test]
    fn vectors_round_trip_and_reject_wrong_lengths() {
        let s = wiggly(3)[2];
        assert_eq!(State::from_slice(&s.to_vec()).unwrap().to_vec(), s.to_vec());
        assert!(State::from_slice(&[0.0; 10]).is_none());
        let a = encode(&wiggly(3)[1], &s);
        let back = Action::from_slice(&a.to_vec()).unwrap();
        assert!(back.dq.angle_to(&a.dq) < 1e-15);
        // A predicted rotation off the hemisphere and off unit length is mended.
        let mut v = a.to_vec();
        for x in &mut v[6..10] {
            *x *= -2.0;
        }
        let mended = Action::from_slice(&v).unwrap();
        assert!(mended.dq.w >= 0.0 && mended.dq.angle_to(&a.dq) < 1e-12);
        assert_eq!(decode(&s, &[Action::hold(0.3)])[0].gripper, 0.3);
    }
}
