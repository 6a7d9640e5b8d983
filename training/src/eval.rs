//! Offline evaluation: DDIM chunks of a policy against the labels of held-out frames, in the
//! normalised space and as poses decoded with the labeling codec from each frame's state.

use serde::{Deserialize, Deserializer, Serialize};
use tch::{Device, Kind, Tensor};

use mumi_labeling::{Action, State, decode};

use crate::batch::{BatchTensors, seed_of};
use crate::config::TrainConfig;
use crate::dataset::Dataset;
use crate::net::Net;

/// Errors of sampled chunks against labels, means over the valid steps of every chunk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfflineMetrics {
    /// Chunks evaluated.
    pub samples: usize,
    /// Mean |sampled − label| of the normalised actions (all 11 dimensions).
    #[serde(deserialize_with = "f64_or_nan")]
    pub normalised_l1: f64,
    /// Base position along the decoded chunk, mm.
    #[serde(deserialize_with = "f64_or_nan")]
    pub base_mm: f64,
    /// Base heading, degrees.
    #[serde(deserialize_with = "f64_or_nan")]
    pub base_deg: f64,
    /// Hand position, mm.
    #[serde(deserialize_with = "f64_or_nan")]
    pub hand_mm: f64,
    /// Hand orientation, degrees.
    #[serde(deserialize_with = "f64_or_nan")]
    pub hand_deg: f64,
    /// Gripper aperture (of `[0, 1]`).
    #[serde(deserialize_with = "f64_or_nan")]
    pub gripper: f64,
    /// Hand position at each chunk's last valid step, mm.
    #[serde(deserialize_with = "f64_or_nan")]
    pub hand_endpoint_mm: f64,
    /// The mean signed hand error (sampled − label) at each chunk's last valid step, in
    /// the state's hand frame (the chest camera's optical frame: x right, y down, z
    /// forward; `W_c` for the global variant), mm. Far from zero against
    /// [`hand_endpoint_mm`](Self::hand_endpoint_mm), the network reaches with a systematic
    /// offset (e.g. stops above its targets), not with scatter.
    #[serde(default, deserialize_with = "f64s_or_nan")]
    pub hand_endpoint_bias_mm: [f64; 3],
    /// The chunks whose label closes or opens the gripper: how the sampled chunk does at
    /// that event, the moment a grasp or a placement succeeds or fails. `None` in runs
    /// evaluated before it was measured, or where no evaluated label has an event.
    #[serde(default)]
    pub gripper_events: Option<GripperEventMetrics>,
}

/// A sampled chunk against its label at the label's gripper event: the first step at which
/// the label's aperture crosses [`GRIPPER_EVENT_APERTURE`] (closing or opening) from the
/// frame's state. The sampled chunk's event is its first crossing in the same direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GripperEventMetrics {
    /// Chunks whose label has an event.
    pub chunks: usize,
    /// Of those, chunks whose sample does not cross in the same direction anywhere in its
    /// horizon (the gripper is not moved where the demonstration moves it).
    pub missed: usize,
    /// Mean |sampled event step − label event step| over the chunks with both, in steps
    /// of the label rate (10 Hz: 100 ms); `None` when no sample has the event.
    pub timing_steps: Option<f64>,
    /// Mean hand position error at the label's event step (the sampled hand where the
    /// demonstration's hand closed or opened), mm, in the state's hand frame.
    #[serde(deserialize_with = "f64_or_nan")]
    pub hand_mm: f64,
    /// Mean distance from the sampled hand at the sampled event to the label's hand at the
    /// label's event, mm: how far from the demonstration's grasp or release point the
    /// sampled gripper acts. The one that decides a grasp (tolerance 4 cm in `mumi_sim`).
    /// `None` when no sample has the event.
    pub hand_at_sampled_event_mm: Option<f64>,
    /// Mean signed error at the label's event step (sampled − label), mm, the hand frame's
    /// axes (chest camera: x right, y down, z forward).
    #[serde(deserialize_with = "f64s_or_nan")]
    pub hand_bias_mm: [f64; 3],
}

/// The aperture (of `[0, 1]`) whose crossing is a gripper event: the simulated robot's
/// grasp threshold.
pub const GRIPPER_EVENT_APERTURE: f64 = 0.5;

/// The first step of `states` whose gripper lies on the other side of
/// [`GRIPPER_EVENT_APERTURE`] from `from`'s, with the direction (`true` = closing).
fn gripper_event(from: &State, states: &[State]) -> Option<(usize, bool)> {
    let open = from.gripper >= GRIPPER_EVENT_APERTURE;
    states
        .iter()
        .position(|s| (s.gripper >= GRIPPER_EVENT_APERTURE) != open)
        .map(|k| (k, open))
}

/// Running sums of [`GripperEventMetrics`].
#[derive(Default)]
struct EventAcc {
    chunks: usize,
    missed: usize,
    both: usize,
    timing_steps: f64,
    hand_mm: f64,
    hand_at_sampled_event_mm: f64,
    bias_mm: [f64; 3],
}

impl EventAcc {
    /// Adds one chunk: `from` its start, `sampled` and `label` the decoded states.
    fn add(&mut self, from: &State, sampled: &[State], label: &[State]) {
        let Some((k, closing)) = gripper_event(from, label) else {
            return;
        };
        self.chunks += 1;
        let at_label = sampled[k].hand_p_m - label[k].hand_p_m;
        self.hand_mm += 1e3 * at_label.norm();
        for (b, e) in self.bias_mm.iter_mut().zip(at_label.iter()) {
            *b += 1e3 * e;
        }
        match gripper_event(from, sampled) {
            Some((j, c)) if c == closing => {
                self.both += 1;
                self.timing_steps += j.abs_diff(k) as f64;
                self.hand_at_sampled_event_mm +=
                    1e3 * (sampled[j].hand_p_m - label[k].hand_p_m).norm();
            }
            _ => self.missed += 1,
        }
    }

    fn finish(&self) -> Option<GripperEventMetrics> {
        if self.chunks == 0 {
            return None;
        }
        let over = |x: f64, n: usize| if n == 0 { f64::NAN } else { x / n as f64 };
        Some(GripperEventMetrics {
            chunks: self.chunks,
            missed: self.missed,
            timing_steps: (self.both > 0).then(|| self.timing_steps / self.both as f64),
            hand_mm: over(self.hand_mm, self.chunks),
            hand_at_sampled_event_mm: (self.both > 0)
                .then(|| self.hand_at_sampled_event_mm / self.both as f64),
            hand_bias_mm: self.bias_mm.map(|b| over(b, self.chunks)),
        })
    }
}

/// A mean of nothing is `NaN`, which JSON writes as `null`: read back as `NaN`, so a run
/// whose metrics have one still loads.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// [`f64_or_nan`] for each of three.
fn f64s_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    Ok(<[Option<f64>; 3]>::deserialize(d)?.map(|x| x.unwrap_or(f64::NAN)))
}

const EVAL_SAMPLING: u64 = 5;

/// A chunk tensor `(horizon, 11)` as rows.
pub(crate) fn rows(t: &Tensor) -> Vec<[f64; 11]> {
    let v: Vec<f32> = Vec::try_from(t.to_kind(Kind::Float).flatten(0, -1)).unwrap_or_default();
    v.chunks_exact(11)
        .map(|c| std::array::from_fn(|d| f64::from(c[d])))
        .collect()
}

/// Normalised actions denormalised and decoded from `from`: the states after each.
pub(crate) fn states(data: &Dataset, from: &State, normalised: &[[f64; 11]]) -> Vec<State> {
    let actions: Vec<Action> = normalised
        .iter()
        .map(|a| Action::from_slice(&data.stats.action.denormalize(a)).unwrap_or(Action::hold(1.0)))
        .collect();
    decode(from, &actions)
}

/// Running sums of sampled chunks against their labels, both decoded to poses from the same
/// state: what [`evaluate`] measures on held-out frames, and what a policy run beside a
/// replay measures on the robot's own observations (`mumi_deploy`'s shadow).
#[derive(Default)]
pub struct PoseErrors {
    /// Normalised L1, base mm, base degrees, hand mm, hand degrees, gripper.
    per_step: [f64; 6],
    endpoint_mm: f64,
    bias_mm: [f64; 3],
    steps: usize,
    /// Steps with a normalised L1 term (none for chunks compared only as poses).
    l1_steps: usize,
    chunks: usize,
    events: EventAcc,
}

impl PoseErrors {
    /// Adds one chunk: `from` the state it starts from, `sampled` and `label` the states
    /// after each of its actions (compared over the shorter of the two).
    pub fn add(&mut self, from: &State, sampled: &[State], label: &[State]) {
        let n = sampled.len().min(label.len());
        if n == 0 {
            return;
        }
        let (ss, ls) = (&sampled[..n], &label[..n]);
        self.events.add(from, ss, ls);
        for (a, b) in ss.iter().zip(ls) {
            let d = a.base.between(&b.base);
            self.per_step[1] += 1e3 * d.x_m.hypot(d.y_m);
            self.per_step[2] += d.yaw_rad.abs().to_degrees();
            self.per_step[3] += 1e3 * (a.hand_p_m - b.hand_p_m).norm();
            self.per_step[4] += a.hand_q.angle_to(&b.hand_q).to_degrees();
            self.per_step[5] += (a.gripper - b.gripper).abs();
        }
        let end = ss[n - 1].hand_p_m - ls[n - 1].hand_p_m;
        self.endpoint_mm += 1e3 * end.norm();
        for (b, e) in self.bias_mm.iter_mut().zip(end.iter()) {
            *b += 1e3 * e;
        }
        self.steps += n;
        self.chunks += 1;
    }

    /// Adds the normalised L1 of one chunk's steps (all 11 dimensions).
    fn add_normalised(&mut self, sampled: &[[f64; 11]], label: &[[f64; 11]]) {
        for (a, b) in sampled.iter().zip(label) {
            self.per_step[0] += a.iter().zip(b).map(|(a, b)| (a - b).abs()).sum::<f64>() / 11.0;
            self.l1_steps += 1;
        }
    }

    /// The means so far (`NaN` where nothing was added; `normalised_l1` is `NaN` for
    /// chunks compared only as poses).
    pub fn metrics(&self) -> OfflineMetrics {
        let over = |x: f64, n: usize| if n == 0 { f64::NAN } else { x / n as f64 };
        let step = |i: usize| over(self.per_step[i], self.steps);
        OfflineMetrics {
            samples: self.chunks,
            normalised_l1: over(self.per_step[0], self.l1_steps),
            base_mm: step(1),
            base_deg: step(2),
            hand_mm: step(3),
            hand_deg: step(4),
            gripper: step(5),
            hand_endpoint_mm: over(self.endpoint_mm, self.chunks),
            hand_endpoint_bias_mm: self.bias_mm.map(|b| over(b, self.chunks)),
            gripper_events: self.events.finish(),
        }
    }
}

/// Samples a chunk for every row (batches of the config's size, noise fixed by its seed)
/// and measures it against the row's label.
pub fn evaluate(
    policy: &Net,
    data: &Dataset,
    eval_rows: &[usize],
    cfg: &TrainConfig,
    device: Device,
) -> OfflineMetrics {
    tch::manual_seed(seed_of(cfg.seed, EVAL_SAMPLING, 0) as i64);
    let mut errors = PoseErrors::default();
    for part in eval_rows.chunks(cfg.batch_size.max(1)) {
        let b = BatchTensors::gather(data, part, cfg.image_crop, None, device);
        let sampled =
            tch::no_grad(|| policy.sample(&b.obs(), &policy.noise(b.state.size()[0], device)))
                .to_device(Device::Cpu);
        for (i, &row) in part.iter().enumerate() {
            let s = rows(&sampled.get(i as i64));
            let l = rows(&data.chunks.get(row as i64));
            let mask: Vec<f32> = Vec::try_from(data.mask.get(row as i64)).unwrap_or_default();
            let n = mask
                .iter()
                .take_while(|m| **m > 0.5)
                .count()
                .min(s.len())
                .min(l.len());
            if n == 0 {
                continue;
            }
            let from = &data.raw_states[row];
            errors.add_normalised(&s[..n], &l[..n]);
            errors.add(
                from,
                &states(data, from, &s[..n]),
                &states(data, from, &l[..n]),
            );
        }
    }
    errors.metrics()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::{Se2, UnitQuaternion, Vector3};

    /// A state with the hand at `x_m` to the right and the gripper at `gripper`.
    fn at(x_m: f64, gripper: f64) -> State {
        State {
            base: Se2::identity(),
            hand_p_m: Vector3::new(x_m, 0.0, 0.4),
            hand_q: UnitQuaternion::identity(),
            gripper,
        }
    }

    #[test]
    fn a_late_close_is_timed_and_measured_from_the_demonstrations_grasp_point() {
        let from = at(0.0, 1.0);
        // The demonstration closes at step 2 with the hand 2 cm right; the sample reaches
        // the same place but moves on and closes at step 4, 6 cm right.
        let label = [
            at(0.01, 1.0),
            at(0.02, 1.0),
            at(0.02, 0.0),
            at(0.02, 0.0),
            at(0.02, 0.0),
        ];
        let sampled = [
            at(0.01, 1.0),
            at(0.03, 1.0),
            at(0.04, 1.0),
            at(0.05, 0.9),
            at(0.08, 0.2),
        ];
        let mut acc = EventAcc::default();
        acc.add(&from, &sampled, &label);
        let m = acc.finish().expect("one event");
        assert_eq!((m.chunks, m.missed), (1, 0));
        assert!((m.timing_steps.unwrap() - 2.0).abs() < 1e-9, "{m:?}");
        assert!((m.hand_mm - 20.0).abs() < 1e-6, "{m:?}");
        assert!((m.hand_bias_mm[0] - 20.0).abs() < 1e-6, "{m:?}");
        assert!(
            (m.hand_at_sampled_event_mm.unwrap() - 60.0).abs() < 1e-6,
            "{m:?}"
        );
    }

    #[test]
    fn a_sample_that_opens_where_the_label_closes_misses_the_event() {
        let from = at(0.0, 0.3);
        // The label opens (a release); the sample stays closed: missed. A label with no
        // event is not counted at all.
        let label = [at(0.0, 0.3), at(0.0, 0.8)];
        let sampled = [at(0.0, 0.3), at(0.0, 0.2)];
        let mut acc = EventAcc::default();
        acc.add(&from, &sampled, &label);
        acc.add(&from, &sampled, &sampled);
        let m = acc.finish().expect("one event");
        assert_eq!((m.chunks, m.missed), (1, 1));
        assert!(m.timing_steps.is_none() && m.hand_at_sampled_event_mm.is_none());
        assert!(EventAcc::default().finish().is_none());
        // A run's metrics are read back from run.json: every event missed still round-trips.
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(
            serde_json::from_str::<GripperEventMetrics>(&text).unwrap(),
            m
        );
        // So does a mean of nothing (NaN, written as null).
        let none = PoseErrors::default().metrics();
        let text = serde_json::to_string(&none).unwrap();
        let back: OfflineMetrics = serde_json::from_str(&text).unwrap();
        assert!(
            back.hand_mm.is_nan() && back.hand_endpoint_bias_mm[0].is_nan(),
            "{text}"
        );
    }
}
