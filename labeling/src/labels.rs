//! Labels of a session: its states, one-step motion history and actions, after the
//! non-holonomic projection of the base path (paper eq. 5), in one of two variants; chunks of
//! `T_p` actions with a validity mask; per-dimension normalisation.

use mumi_kinematics::{
    Isometry3, Se2, Translation3, UnicycleStep, UnitQuaternion, Vector3, project_nonholonomic,
};
use serde::{Deserialize, Serialize};

use crate::codec::{Action, DIM, State, encode};

/// Which frame the hand pose is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The paper's: the hand relative to the chest camera, `T^{C_c}_{C_h}`.
    Chest,
    /// The ablation baseline: the hand in a world frame fixed at the session's (or the
    /// episode's) first frame — the level frame `L_0` at the chest camera's centre with the
    /// base's heading, `T^{L_0}_{C_h}` — so walking moves it as much as reaching does.
    Global,
}

impl Variant {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Chest => "chest",
            Variant::Global => "global",
        }
    }

    /// The variant of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "chest" => Some(Variant::Chest),
            "global" => Some(Variant::Global),
            _ => None,
        }
    }
}

/// One 10 Hz frame of a session, as labeling reads it from the catalog.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInput {
    /// The chest camera's SE(2) projection in `W_c`.
    pub base: Se2,
    /// `T^{W_c}_{C_c}`.
    pub chest: Isometry3<f64>,
    /// `T^{C_c}_{C_h}`.
    pub rel: Isometry3<f64>,
    /// `T^{W_c}_{C_h}`.
    pub hand: Isometry3<f64>,
    /// Gripper aperture, NaN where unknown.
    pub gripper: f64,
}

/// A session's labels, frame by frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionLabels {
    /// `s_t`.
    pub states: Vec<State>,
    /// `Δs_{t-1}` (the hold action at t = 0).
    pub delta_states: Vec<Action>,
    /// `a_t`, taking `s_t` to `s_{t+1}` (the hold action at the last frame).
    pub actions: Vec<Action>,
    /// Whether `a_t` is a real step (false at the last frame).
    pub valid: Vec<bool>,
    /// The lateral speed the projection dropped, per step, m/s.
    pub lateral_mps: Vec<f64>,
    /// Frames whose gripper was unknown and was filled from a neighbour.
    pub gripper_filled: usize,
}

impl SessionLabels {
    /// The 0.99-quantile of the dropped lateral speed, m/s (the paper expects < 0.03;
    /// [`mumi_kinematics::lateral_speed_q99_mps`], the sessions' `lateral_v_q99_mps`).
    pub fn lateral_v_q99_mps(&self) -> f64 {
        mumi_kinematics::lateral_speed_q99_mps(&self.lateral_mps).unwrap_or(0.0)
    }
}

/// `W_c ← L`: the level frame at a chest camera pose, its heading the base's (x forward, y
/// left, z up); the global variant's hand frame is the first frame's.
pub fn level_frame(chest: &Isometry3<f64>, base: &Se2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(chest.translation.vector),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base.yaw_rad),
    )
}

/// `T^{L_0}_{L}`: one level frame in another at the same height, from the base poses.
pub fn level_from_base(base: &Se2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(base.x_m, base.y_m, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base.yaw_rad),
    )
}

/// `Δs_{t-1}`, as labels and deployment both compute it: the codec's action from `prev` to
/// `now` with the base increment projected onto unicycle motion over `dt_s` (paper eq. 5:
/// forward speed and yaw rate kept, lateral speed dropped), so a measured history carries no
/// more sideways motion than the projected labels do.
pub fn delta_state(prev: &State, now: &State, dt_s: f64) -> Action {
    let mut a = encode(prev, now);
    let step = UnicycleStep::between(&prev.base, &now.base, dt_s);
    a.base = step.integrate(&Se2::identity(), dt_s);
    a
}

/// Labels a session's frames (10 Hz, `dt_s` apart): the base relative to the first frame,
/// projected onto unicycle motion; the hand in the variant's frame; actions by the codec.
pub fn label_session(frames: &[FrameInput], variant: Variant, dt_s: f64) -> SessionLabels {
    let n = frames.len();
    let origin = frames.first().map(|f| f.base).unwrap_or_default();
    let world_from_level0 = frames
        .first()
        .map(|f| level_frame(&f.chest, &f.base))
        .unwrap_or_else(Isometry3::identity);
    let relative: Vec<Se2> = frames.iter().map(|f| origin.between(&f.base)).collect();
    let (base, lateral_mps) = project_nonholonomic(&relative, dt_s);
    // Unknown gripper values: the previous known one, else the next, else open.
    let mut gripper: Vec<f64> = frames.iter().map(|f| f.gripper).collect();
    let mut filled = 0;
    let first_known = gripper
        .iter()
        .copied()
        .find(|g| g.is_finite())
        .unwrap_or(1.0);
    let mut last = first_known;
    for g in &mut gripper {
        if g.is_finite() {
            last = *g;
        } else {
            *g = last;
            filled += 1;
        }
    }
    let states: Vec<State> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let hand = match variant {
                Variant::Chest => f.rel,
                Variant::Global => world_from_level0.inverse() * f.hand,
            };
            State {
                base: base[i],
                hand_p_m: hand.translation.vector,
                hand_q: hand.rotation,
                gripper: gripper[i].clamp(0.0, 1.0),
            }
        })
        .collect();
    let mut actions = Vec::with_capacity(n);
    let mut valid = Vec::with_capacity(n);
    for i in 0..n {
        match states.get(i + 1) {
            Some(next) => {
                actions.push(encode(&states[i], next));
                valid.push(true);
            }
            None => {
                actions.push(Action::hold(states[i].gripper));
                valid.push(false);
            }
        }
    }
    let delta_states = (0..n)
        .map(|i| {
            if i == 0 {
                Action::hold(states[0].gripper)
            } else {
                delta_state(&states[i - 1], &states[i], dt_s)
            }
        })
        .collect();
    SessionLabels {
        states,
        delta_states,
        actions,
        valid,
        lateral_mps,
        gripper_filled: filled,
    }
}

/// The chunk of `horizon` actions starting at frame `t`, with its validity mask: past the
/// session's last real step the chunk is padded with the hold action (no motion, the last
/// gripper target), masked out.
pub fn chunk(labels: &SessionLabels, t: usize, horizon: usize) -> (Vec<Action>, Vec<bool>) {
    let mut out = Vec::with_capacity(horizon);
    let mut mask = Vec::with_capacity(horizon);
    let mut hold = labels
        .states
        .last()
        .map(|s| Action::hold(s.gripper))
        .unwrap_or(Action::hold(1.0));
    for k in 0..horizon {
        match labels.actions.get(t + k).zip(labels.valid.get(t + k)) {
            Some((a, true)) => {
                hold = Action::hold(a.gripper);
                out.push(*a);
                mask.push(true);
            }
            _ => {
                out.push(hold);
                mask.push(false);
            }
        }
    }
    (out, mask)
}

/// Per-dimension normalisation to `[-1, 1]` by the range seen: `x' = (x − mid) / half`,
/// `half = max(range / 2, floor)`. The floor is the dimension's physical noise (see
/// [`STATE_FLOOR`], [`ACTION_FLOOR`]), so a near-constant dimension (the lateral base
/// increment after the unicycle projection, a rotation increment's `w`) is neither blown up
/// (a network error of 0.05 is 0.05 floors, not metres) nor left in metres; a truly constant
/// one (range ≤ [`CONSTANT_RANGE`]) is fixed: it normalises to 0 and denormalises to its
/// value whatever the network says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Smallest value seen per dimension.
    pub min: Vec<f64>,
    /// Largest value seen per dimension.
    pub max: Vec<f64>,
    /// Smallest half-range per dimension (label sets older than the floors have none: 0).
    #[serde(default)]
    pub floor: Vec<f64>,
}

/// Ranges at or below this are constant: fixed at their value.
pub const CONSTANT_RANGE: f64 = 1e-9;

/// Half-range floors of a state: base x, y (m), yaw (rad); hand position (m), quaternion;
/// gripper. A few times what ingest resolves.
pub const STATE_FLOOR: [f64; DIM] = [
    0.05, 0.05, 0.05, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05,
];

/// Half-range floors of an action (and of `Δs`), per 10 Hz step: base Δx, Δy (m), Δθ
/// (rad); hand Δp (m), Δq; gripper.
pub const ACTION_FLOOR: [f64; DIM] = [
    0.002, 0.002, 0.002, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.05,
];

impl Normalizer {
    /// The ranges of `rows` (each `DIM` long), with half-range floors `floor`.
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f64; DIM]>, floor: &[f64; DIM]) -> Self {
        let mut min = vec![f64::INFINITY; DIM];
        let mut max = vec![f64::NEG_INFINITY; DIM];
        for r in rows {
            for d in 0..DIM {
                if r[d].is_finite() {
                    min[d] = min[d].min(r[d]);
                    max[d] = max[d].max(r[d]);
                }
            }
        }
        for d in 0..DIM {
            if !min[d].is_finite() {
                (min[d], max[d]) = (0.0, 0.0);
            }
        }
        Self {
            min,
            max,
            floor: floor.to_vec(),
        }
    }

    /// Whether dimension `d` is constant (fixed at its value).
    pub fn is_fixed(&self, d: usize) -> bool {
        self.max[d] - self.min[d] <= CONSTANT_RANGE
    }

    fn mid_half(&self, d: usize) -> (f64, f64) {
        let range = self.max[d] - self.min[d];
        let mid = (self.max[d] + self.min[d]) / 2.0;
        let floor = self.floor.get(d).copied().unwrap_or(0.0);
        (mid, (range / 2.0).max(floor).max(CONSTANT_RANGE))
    }

    /// Normalises one row.
    pub fn normalize(&self, x: &[f64; DIM]) -> [f64; DIM] {
        std::array::from_fn(|d| {
            if self.is_fixed(d) {
                return 0.0;
            }
            let (mid, half) = self.mid_half(d);
            (x[d] - mid) / half
        })
    }

    /// Undoes [`normalize`](Self::normalize); a fixed dimension is its value.
    pub fn denormalize(&self, x: &[f64; DIM]) -> [f64; DIM] {
        std::array::from_fn(|d| {
            let (mid, half) = self.mid_half(d);
            if self.is_fixed(d) {
                return mid;
            }
            x[d] * half + mid
        })
    }
}

/// Normalisation statistics of a label set: state, motion history and action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Of `s_t`.
    pub state: Normalizer,
    /// Of `Δs_{t-1}`.
    pub delta_state: Normalizer,
    /// Of `a_t` (valid steps only).
    pub action: Normalizer,
}

impl Stats {
    /// The statistics over sessions' labels.
    pub fn fit(sessions: &[&SessionLabels]) -> Self {
        let states: Vec<[f64; DIM]> = sessions
            .iter()
            .flat_map(|s| s.states.iter().map(State::to_vec))
            .collect();
        let deltas: Vec<[f64; DIM]> = sessions
            .iter()
            .flat_map(|s| s.delta_states.iter().map(Action::to_vec))
            .collect();
        let actions: Vec<[f64; DIM]> = sessions
            .iter()
            .flat_map(|s| {
                s.actions
                    .iter()
                    .zip(&s.valid)
                    .filter(|(_, v)| **v)
                    .map(|(a, _)| a.to_vec())
            })
            .collect();
        Self {
            state: Normalizer::fit(&states, &STATE_FLOOR),
            delta_state: Normalizer::fit(&deltas, &ACTION_FLOOR),
            action: Normalizer::fit(&actions, &ACTION_FLOOR),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::decode;
    use approx::assert_relative_eq;
    use nalgebra::{Translation3, UnitQuaternion};

    fn frames(n: usize, sideways_mps: f64) -> Vec<FrameInput> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.1;
                let rel = Isometry3::from_parts(
                    Translation3::new(0.2, 0.2 + 0.02 * t.sin(), 0.4),
                    UnitQuaternion::from_euler_angles(0.0, 0.1 * t, 0.0),
                );
                let base = Se2::new(1.0 + 0.3 * t, -0.5 + sideways_mps * t, 0.2);
                let chest = Isometry3::from_parts(
                    Translation3::new(base.x_m, base.y_m, 1.3),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, base.yaw_rad),
                );
                FrameInput {
                    base,
                    chest,
                    rel,
                    hand: chest * rel,
                    gripper: if k == 3 { f64::NAN } else { 0.8 },
                }
            })
            .collect()
    }

    #[test]
    fn labels_start_at_the_origin_and_decode_back() {
        let f = frames(50, 0.0);
        let l = label_session(&f, Variant::Chest, 0.1);
        assert!(
            l.states[0].base.translation().norm() < 1e-12 && l.states[0].base.yaw_rad.abs() < 1e-12
        );
        assert_eq!(l.gripper_filled, 1);
        assert!(!l.valid[49] && l.valid[48]);
        let decoded = decode(&l.states[0], &l.actions[..49]);
        for (d, s) in decoded.iter().zip(&l.states[1..]) {
            assert_relative_eq!(d.base.x_m, s.base.x_m, epsilon = 1e-12);
            assert_relative_eq!(d.hand_p_m, s.hand_p_m, epsilon = 1e-12);
        }
        assert_eq!(l.delta_states[5], l.actions[4]);
        // Chest variant: the hand in the chest frame; global: in the first frame's level
        // frame (heading 0.2 rad), where the walk (0.3 m/s along W_c's x) moves it too.
        assert_relative_eq!(
            l.states[10].hand_p_m,
            f[10].rel.translation.vector,
            epsilon = 1e-12
        );
        let g = label_session(&f, Variant::Global, 0.1);
        let level0 = level_frame(&f[0].chest, &f[0].base);
        assert_relative_eq!(
            g.states[10].hand_p_m,
            (level0.inverse() * f[10].hand).translation.vector,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            g.states[10].hand_p_m - g.states[0].hand_p_m,
            l.states[10].hand_p_m - l.states[0].hand_p_m
                + Vector3::new(0.3 * 0.2f64.cos(), -0.3 * 0.2f64.sin(), 0.0),
            epsilon = 1e-9
        );
        // The history is the action that led here.
        assert_eq!(g.delta_states[0], Action::hold(0.8));
        for i in 1..49 {
            let (d, a) = (g.delta_states[i].to_vec(), g.actions[i - 1].to_vec());
            for k in 0..DIM {
                assert_relative_eq!(d[k], a[k], epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn lateral_motion_is_projected_away_and_measured() {
        let l = label_session(&frames(50, 0.03), Variant::Chest, 0.1);
        // Walking (0.3, 0.03) m/s in W_c with the heading at 0.2 rad: the lateral part.
        let expect = (-0.3 * 0.2f64.sin() + 0.03 * 0.2f64.cos()).abs();
        assert!(
            (l.lateral_v_q99_mps() - expect).abs() < 1e-9,
            "{}",
            l.lateral_v_q99_mps()
        );
        // The projected base only moves along its heading: each action's Δy is ~0.
        assert!(l.actions.iter().all(|a| a.base.y_m.abs() < 1e-12));
    }

    #[test]
    fn chunks_pad_with_hold_and_mask() {
        let l = label_session(&frames(20, 0.0), Variant::Chest, 0.1);
        let (c, m) = chunk(&l, 10, 16);
        assert_eq!(c.len(), 16);
        assert_eq!(m.iter().filter(|v| **v).count(), 9); // actions 10..=18 are real
        assert_eq!(c[15].base, Se2::identity());
        assert_eq!(c[15].gripper, l.actions[18].gripper);
        let (c0, m0) = chunk(&l, 0, 16);
        assert!(m0.iter().all(|v| *v));
        assert_eq!(c0[3], l.actions[3]);
    }

    #[test]
    fn normalisation_maps_ranges_to_unit_fixes_constants_and_floors_near_constants() {
        let rows = [[0.0; DIM], [2.0; DIM]].map(|mut r| {
            r[4] = 5.0; // a constant dimension
            r
        });
        let mut rows = rows.to_vec();
        // A near-constant one: 1e-5 of range, below its floor of 1e-3.
        rows[1][5] = 1e-5;
        let n = Normalizer::fit(rows.iter(), &ACTION_FLOOR);
        let lo = n.normalize(&rows[0]);
        let hi = n.normalize(&rows[1]);
        assert_relative_eq!(lo[0], -1.0);
        assert_relative_eq!(hi[0], 1.0);
        // Constant: fixed at 0 normalised and at its value denormalised, whatever comes in.
        assert!(n.is_fixed(4) && !n.is_fixed(5));
        assert_eq!(lo[4], 0.0);
        let mut noisy = [0.3; DIM];
        noisy[4] = 0.7;
        assert_eq!(n.denormalize(&noisy)[4], 5.0);
        // Near-constant: scaled by the floor, so a network error of 0.1 is 0.1 mm, not
        // 0.1 m and not 20 m.
        assert_relative_eq!(hi[5] - lo[5], 1e-5 / ACTION_FLOOR[5], epsilon = 1e-12);
        let mut out = n.normalize(&rows[1]);
        out[5] += 0.1;
        let err = n.denormalize(&out)[5] - rows[1][5];
        assert_relative_eq!(err, 0.1 * ACTION_FLOOR[5], epsilon = 1e-12);
        let mut x = rows[1];
        x[0] = 1.5;
        let back = n.denormalize(&n.normalize(&x));
        for d in (0..DIM).filter(|&d| d != 4) {
            assert_relative_eq!(back[d], x[d], epsilon = 1e-12);
        }
        // A label set written before the floors (none stored) still round-trips.
        let old: Normalizer = serde_json::from_str(
            r#"{"min":[0,0,0,0,0,0,0,0,0,0,0],"max":[1,1,1,1,1,1,1,1,1,1,1]}"#,
        )
        .unwrap();
        assert_relative_eq!(old.normalize(&[1.0; DIM])[3], 1.0);
    }

    #[test]
    fn the_history_drops_lateral_motion_as_the_labels_do() {
        let s = |x: f64, y: f64| State {
            base: Se2::new(x, y, 0.0),
            hand_p_m: Vector3::zeros(),
            hand_q: UnitQuaternion::identity(),
            gripper: 1.0,
        };
        // Measured: 3 cm forward, 5 mm sideways (odometry noise); the history keeps the
        // forward part only.
        let d = delta_state(&s(0.0, 0.0), &s(0.03, 0.005), 0.1);
        assert_relative_eq!(d.base.x_m, 0.03, epsilon = 1e-12);
        assert!(d.base.y_m.abs() < 1e-12);
    }
}
