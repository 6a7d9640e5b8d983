//! Offline evaluation: DDIM chunks of a policy against the labels of held-out frames, in the
//! normalised space and as poses decoded with the labeling codec from each frame's state.

use serde::{Deserialize, Serialize};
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
    pub normalised_l1: f64,
    /// Base position along the decoded chunk, mm.
    pub base_mm: f64,
    /// Base heading, degrees.
    pub base_deg: f64,
    /// Hand position, mm.
    pub hand_mm: f64,
    /// Hand orientation, degrees.
    pub hand_deg: f64,
    /// Gripper aperture (of `[0, 1]`).
    pub gripper: f64,
    /// Hand position at each chunk's last valid step, mm.
    pub hand_endpoint_mm: f64,
    /// The mean signed hand error (sampled − label) at each chunk's last valid step, in
    /// the state's hand frame (the chest camera's optical frame: x right, y down, z
    /// forward; `W_c` for the global variant), mm. Far from zero against
    /// [`hand_endpoint_mm`](Self::hand_endpoint_mm), the network reaches with a systematic
    /// offset (e.g. stops above its targets), not with scatter.
    #[serde(default)]
    pub hand_endpoint_bias_mm: [f64; 3],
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
    let mut acc = [0.0f64; 7];
    let mut bias = [0.0f64; 3];
    let (mut steps, mut chunks) = (0usize, 0usize);
    for part in eval_rows.chunks(cfg.batch_size.max(1)) {
        let b = BatchTensors::gather(data, part, cfg.image_crop, None, device);
        let sampled =
            tch::no_grad(|| policy.sample(&b.obs(), &policy.noise(b.state.size()[0], device)))
                .to_device(Device::Cpu);
        for (i, &row) in part.iter().enumerate() {
            let s = rows(&sampled.get(i as i64));
            let l = rows(&data.chunks.get(row as i64));
            let mask: Vec<f32> = Vec::try_from(data.mask.get(row as i64)).unwrap_or_default();
            let n = mask.iter().take_while(|m| **m > 0.5).count();
            if n == 0 {
                continue;
            }
            let from = &data.raw_states[row];
            let (ss, ls) = (states(data, from, &s[..n]), states(data, from, &l[..n]));
            for k in 0..n {
                acc[0] += s[k]
                    .iter()
                    .zip(&l[k])
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f64>()
                    / 11.0;
                let (a, b) = (&ss[k], &ls[k]);
                let d = a.base.between(&b.base);
                acc[1] += 1e3 * d.x_m.hypot(d.y_m);
                acc[2] += d.yaw_rad.abs().to_degrees();
                acc[3] += 1e3 * (a.hand_p_m - b.hand_p_m).norm();
                acc[4] += a.hand_q.angle_to(&b.hand_q).to_degrees();
                acc[5] += (a.gripper - b.gripper).abs();
            }
            let end = ss[n - 1].hand_p_m - ls[n - 1].hand_p_m;
            acc[6] += 1e3 * end.norm();
            for (b, e) in bias.iter_mut().zip(end.iter()) {
                *b += 1e3 * e;
            }
            steps += n;
            chunks += 1;
        }
    }
    let per_step = |x: f64| {
        if steps == 0 {
            f64::NAN
        } else {
            x / steps as f64
        }
    };
    let per_chunk = |x: f64| {
        if chunks == 0 {
            f64::NAN
        } else {
            x / chunks as f64
        }
    };
    OfflineMetrics {
        samples: chunks,
        normalised_l1: per_step(acc[0]),
        base_mm: per_step(acc[1]),
        base_deg: per_step(acc[2]),
        hand_mm: per_step(acc[3]),
        hand_deg: per_step(acc[4]),
        gripper: per_step(acc[5]),
        hand_endpoint_mm: per_chunk(acc[6]),
        hand_endpoint_bias_mm: bias.map(per_chunk),
    }
}
