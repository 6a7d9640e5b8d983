//! The inference benchmark: the latency of the full [`Policy::predict`] (two JPEGs decoded
//! and cropped, the shared encoder, the DDIM steps), warm, as p50 and p95 over timed calls
//! with the mean of each part; for a bf16 or mixed policy, the largest difference of its
//! normalised chunk from the f32 one on the same weights and noise.

use std::time::Instant;

use mumi_labeling::{Normalizer, Stats};
use serde::Serialize;

use crate::error::Error;
use crate::inference::{Observation, Policy, Precision};

/// What one benchmark measured (times in ms).
#[derive(Debug, Clone, Serialize)]
pub struct LatencyReport {
    /// The network benchmarked (a run folder, or a preset with random weights).
    pub network: String,
    /// Its number format.
    pub precision: Precision,
    /// Whether the FiLM step projections were cached at load.
    pub film_cache: bool,
    /// The device, lower case.
    pub device: String,
    /// libtorch's intra-op threads.
    pub threads: i32,
    /// Parameters.
    pub parameters: i64,
    /// The network's image side, px.
    pub image_px: i64,
    /// Timed predictions.
    pub iters: usize,
    /// Median latency of `predict`, ms.
    pub p50_ms: f64,
    /// 95th percentile latency, ms.
    pub p95_ms: f64,
    /// Mean image decoding and cropping, ms.
    pub mean_preprocess_ms: f64,
    /// Mean encoder, ms.
    pub mean_encoder_ms: f64,
    /// Mean denoiser (every DDIM step), ms.
    pub mean_denoise_ms: f64,
    /// Largest |this − f32| of a normalised chunk, same weights and noise (bf16, mixed).
    pub max_abs_diff_vs_f32: Option<f64>,
}

/// Times `iters` predictions of `policy` on `obs` (loading warmed it up); `reference` is the
/// f32 policy of the same weights, compared against when `policy` is not f32.
pub fn bench_predict(
    network: String,
    policy: &Policy,
    reference: &Policy,
    obs: &Observation,
    iters: usize,
) -> Result<LatencyReport, Error> {
    let mut total = Vec::with_capacity(iters);
    let mut parts = [0.0f64; 3];
    for _ in 0..iters {
        let t = Instant::now();
        let p = policy.predict(obs)?;
        total.push(t.elapsed().as_secs_f64() * 1e3);
        parts[0] += p.timing.preprocess_ms;
        parts[1] += p.timing.encoder_ms;
        parts[2] += p.timing.denoise_ms;
    }
    let n = iters.max(1) as f64;
    let device = policy.device();
    Ok(LatencyReport {
        network,
        precision: policy.precision(),
        film_cache: policy.film_cache(),
        device: format!("{device:?}").to_lowercase(),
        threads: tch::get_num_threads(),
        parameters: policy
            .var_store()
            .variables()
            .values()
            .map(|t| t.numel() as i64)
            .sum(),
        image_px: policy.config().image_crop,
        iters,
        p50_ms: mumi_kinematics::quantile(&total, 0.5).unwrap_or(f64::NAN),
        p95_ms: mumi_kinematics::quantile(&total, 0.95).unwrap_or(f64::NAN),
        mean_preprocess_ms: parts[0] / n,
        mean_encoder_ms: parts[1] / n,
        mean_denoise_ms: parts[2] / n,
        max_abs_diff_vs_f32: (policy.precision() != Precision::F32)
            .then(|| max_diff(policy, reference)),
    })
}

/// Statistics that map every dimension's `[-1, 1]` to itself: the normalisation of a
/// preset's network with random weights, which has no label set behind it.
pub fn unit_stats() -> Stats {
    let n = Normalizer {
        min: vec![-1.0; 11],
        max: vec![1.0; 11],
        floor: Vec::new(),
    };
    Stats {
        state: n.clone(),
        delta_state: n.clone(),
        action: n,
    }
}

/// The largest |a − b| of two policies' normalised chunks on one random input and one noise.
fn max_diff(a: &Policy, b: &Policy) -> f64 {
    let device = a.device();
    let c = a.config().image_crop;
    let img = tch::Tensor::rand([1, 3, c, c], (tch::Kind::Float, device));
    let s = tch::Tensor::rand([1, 11], (tch::Kind::Float, device)) * 2.0 - 1.0;
    let d = tch::Tensor::zeros([1, 11], (tch::Kind::Float, device));
    a.seed(7);
    let x = a.sample_normalised(&img, &img.flip([3]), &s, &d);
    b.seed(7);
    let y = b.sample_normalised(&img, &img.flip([3]), &s, &d);
    (x - y).abs().max().double_value(&[])
}
