//! Labels of a session: its states, one-step motion history and actions, after the
//! non-holonomic projection of the base path (paper eq. 5), in one of two variants; chunks of
//! `T_p` actions with a validity mask; per-dimension normalisation.

use mumi_kinematics::{Isometry3, Se2, project_nonholonomic};
use serde::{Deserialize, Serialize};

use crate::codec::{Action, DIM, State, encode};

/// Which frame the hand pose is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The paper's: the hand relative to the chest camera, `T^{C_c}_{C_h}`.
    Chest,
    /// The ablation baseline: the hand in the chest VIO world `W_c`.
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
    /// The 0.99-quantile of the dropped lateral speed, m/s (the paper expects < 0.03).
    pub fn lateral_q99_mps(&self) -> f64 {
        let mut v: Vec<f64> = self
            .lateral_mps
            .iter()
            .map(|x| x.abs())
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * 0.99).round() as usize]
    }
}

/// Labels a session's frames (10 Hz, `dt_s` apart): the base relative to the first frame,
/// projected onto unicycle motion; the hand in the variant's frame; actions by the codec.
pub fn label_session(frames: &[FrameInput], variant: Variant, dt_s: f64) -> SessionLabels {
    let n = frames.len();
    let origin = frames.first().map(|f| f.base).unwrap_or_default();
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
                Variant::Global => f.hand,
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
                actions[i - 1]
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

/// Per-dimension normalisation to `[-1, 1]` by the range seen: `x' = (x − mid) / half`; a
/// dimension whose range is below 1e-4 is only centred (`half = 1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Smallest value seen per dimension.
    pub min: Vec<f64>,
    /// Largest value seen per dimension.
    pub max: Vec<f64>,
}

/// Ranges below this are only centred.
pub const MIN_RANGE: f64 = 1e-4;

impl Normalizer {
    /// The ranges of `rows` (each `DIM` long).
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f64; DIM]>) -> Self {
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
        Self { min, max }
    }

    fn mid_half(&self, d: usize) -> (f64, f64) {
        let range = self.max[d] - self.min[d];
        let mid = (self.max[d] + self.min[d]) / 2.0;
        (mid, if range < MIN_RANGE { 1.0 } else { range / 2.0 })
    }

    /// Normalises one row.
    pub fn normalize(&self, x: &[f64; DIM]) -> [f64; DIM] {
        std::array::from_fn(|d| {
            let (mid, half) = self.mid_half(d);
            (x[d] - mid) / half
        })
    }

    /// Undoes [`normalize`](Self::normalize).
    pub fn denormalize(&self, x: &[f64; DIM]) -> [f64; DIM] {
        std::array::from_fn(|d| {
            let (mid, half) = self.mid_half(d);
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
            state: Normalizer::fit(&states),
            delta_state: Normalizer::fit(&deltas),
            action: Normalizer::fit(&actions),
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
                FrameInput {
                    base,
                    rel,
                    hand: Isometry3::translation(base.x_m, base.y_m, 1.0) * rel,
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
        // Chest variant: the hand in the chest frame; global: in W_c.
        assert_relative_eq!(
            l.states[10].hand_p_m,
            f[10].rel.translation.vector,
            epsilon = 1e-12
        );
        let g = label_session(&f, Variant::Global, 0.1);
        assert_relative_eq!(
            g.states[10].hand_p_m,
            f[10].hand.translation.vector,
            epsilon = 1e-12
        );
    }

    #[test]
    fn lateral_motion_is_projected_away_and_measured() {
        let l = label_session(&frames(50, 0.03), Variant::Chest, 0.1);
        // Walking (0.3, 0.03) m/s in W_c with the heading at 0.2 rad: the lateral part.
        let expect = (-0.3 * 0.2f64.sin() + 0.03 * 0.2f64.cos()).abs();
        assert!(
            (l.lateral_q99_mps() - expect).abs() < 1e-9,
            "{}",
            l.lateral_q99_mps()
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
    fn normalisation_maps_ranges_to_unit_and_centres_constants() {
        let rows = [[0.0; DIM], [2.0; DIM]].map(|mut r| {
            r[4] = 5.0; // a constant dimension
            r
        });
        let n = Normalizer::fit(rows.iter());
        let lo = n.normalize(&rows[0]);
        let hi = n.normalize(&rows[1]);
        assert_relative_eq!(lo[0], -1.0);
        assert_relative_eq!(hi[0], 1.0);
        assert_relative_eq!(lo[4], 0.0); // only centred
        let mut x = rows[1];
        x[4] = 5.00005;
        assert_relative_eq!(n.normalize(&x)[4], 0.00005, epsilon = 1e-12);
        assert_eq!(n.denormalize(&n.normalize(&x)), x);
    }
}
