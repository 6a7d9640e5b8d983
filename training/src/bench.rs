//! The inference benchmark: the latency of the full [`Policy::predict`] (two JPEGs decoded
//! and cropped, the shared encoder, the DDIM steps), warm, as p50 and p95 over timed calls
//! with the mean of each part; for a bf16 or mixed policy, the largest difference of its
//! normalised chunk from the f32 one on the same weights and noise. [`compare_pytorch`] runs
//! the same network in PyTorch eager beside it (same weights, input and noise, one run) and
//! gives the ratio.

use std::path::{Path, PathBuf};
use std::time::Instant;

use mumi_labeling::{Normalizer, Stats};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::error::Error;
use crate::inference::{Observation, Policy, Precision};
use crate::net::Net;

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
    /// Whether the machine computes bfloat16 natively ([`Policy::native_bf16`]; `None`:
    /// unknown). Without it, `mixed` and `int8` are slower than f32.
    pub native_bf16: Option<bool>,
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
    /// Largest |this − f32| of a normalised chunk on one seeded input and noise, same weights
    /// (bf16, mixed, int8).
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
        native_bf16: Policy::native_bf16(device),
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

/// One fixed input and noise for comparing two settings of the same weights (or mumi with
/// PyTorch): a seeded uniform chest image in `[0, 1]` (the hand image is its mirror), a
/// uniform normalised state in `[-1, 1]`, a zero history and a standard normal noise `(1,
/// horizon, 11)`. Seeded, so a difference measured on it is the same at every run on one
/// machine.
pub(crate) struct Probe {
    pub chest: Tensor,
    pub hand: Tensor,
    pub state: Tensor,
    pub delta: Tensor,
    pub noise: Tensor,
}

impl Probe {
    /// The probe for `policy`'s image side and horizon, on its device, drawn from libtorch's
    /// global generator seeded with `seed`.
    pub fn new(policy: &Policy, seed: i64) -> Self {
        let cfg = policy.config();
        let c = cfg.image_crop;
        let device = policy.device();
        tch::manual_seed(seed);
        let chest = Tensor::rand([1, 3, c, c], (Kind::Float, Device::Cpu));
        let state = Tensor::rand([1, 11], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let noise = Tensor::randn(
            [1, cfg.policy.horizon, cfg.policy.action_dim],
            (Kind::Float, Device::Cpu),
        );
        Self {
            hand: chest.flip([3]).to_device(device),
            chest: chest.to_device(device),
            state: state.to_device(device),
            delta: Tensor::zeros([1, 11], (Kind::Float, device)),
            noise: noise.to_device(device),
        }
    }

    /// `policy`'s normalised chunk `(1, horizon, 11)` for the probe, on the CPU.
    pub fn chunk(&self, policy: &Policy) -> Tensor {
        policy
            .sample_normalised_from(
                &self.chest,
                &self.hand,
                &self.state,
                &self.delta,
                &self.noise,
            )
            .to_device(Device::Cpu)
    }
}

/// The largest |a − b| of two policies' normalised chunks on the seeded [`Probe`].
fn max_diff(a: &Policy, b: &Policy) -> f64 {
    let probe = Probe::new(b, 13);
    (probe.chunk(a) - probe.chunk(b))
        .abs()
        .max()
        .double_value(&[])
}

/// The PyTorch eager reference of the diffusion policy (`training/python/torch_reference.py`):
/// the same network written as Diffusion Policy's PyTorch code runs it, loading mumi's
/// weights. Embedded, so the benchmark writes it beside its inputs wherever it runs.
pub const TORCH_REFERENCE_PY: &str = include_str!("../python/torch_reference.py");

/// Where the PyTorch reference runs.
#[derive(Debug, Clone)]
pub struct TorchReference {
    /// The Python interpreter (`python3` on the PATH by default).
    pub python: PathBuf,
    /// A folder holding the `torch` package, put on `PYTHONPATH` (`make bench-policy`
    /// installs PyTorch 2.13 into `~/.cache/mumi/torch-py`); `None`: the interpreter's own.
    pub pythonpath: Option<PathBuf>,
}

/// mumi and PyTorch eager on one network, its weights, inputs and noise, in one run: the
/// span both measure is the network (the encoder on both images and every DDIM step), from
/// preprocessed inputs. Times in ms.
#[derive(Debug, Clone, Serialize)]
pub struct TorchComparison {
    /// PyTorch's version string.
    pub torch_version: String,
    /// Intra-op threads of each.
    pub threads: i32,
    /// Timed calls of each (after one warm-up call).
    pub iters: usize,
    /// mumi's precision.
    pub precision: Precision,
    /// PyTorch eager f32, median.
    pub torch_p50_ms: f64,
    /// PyTorch eager f32, 95th percentile.
    pub torch_p95_ms: f64,
    /// PyTorch's mean encoder time.
    pub torch_encoder_ms: f64,
    /// PyTorch's mean denoiser time (every DDIM step).
    pub torch_denoise_ms: f64,
    /// mumi at `precision`, median.
    pub mumi_p50_ms: f64,
    /// mumi at `precision`, 95th percentile.
    pub mumi_p95_ms: f64,
    /// PyTorch's median over mumi's: how many times faster mumi is.
    pub speedup_p50: f64,
    /// Largest |mumi f32 − PyTorch| of the normalised chunk: that both are one network
    /// (rounding, ~1e-5).
    pub f32_max_abs_diff_vs_torch: f64,
    /// Largest |mumi at `precision` − PyTorch| of the normalised chunk (range `[-1, 1]`).
    pub max_abs_diff_vs_torch: f64,
}

/// What the reference script writes (`DIR/torch.json`).
#[derive(Debug, Deserialize)]
struct TorchOut {
    torch_version: String,
    threads: i32,
    p50_ms: f64,
    p95_ms: f64,
    mean_encoder_ms: f64,
    mean_denoise_ms: f64,
    chunk: Vec<f32>,
}

/// Runs `policy` (and its f32 `reference`, the same weights) and the PyTorch eager reference
/// side by side: writes the network's settings, f32 weights, one seeded input and one noise
/// into `dir`, times `iters` calls of mumi's network, then runs the reference on the same
/// files and reads back its times and its chunk.
pub fn compare_pytorch(
    policy: &Policy,
    reference: &Policy,
    torch: &TorchReference,
    iters: usize,
    dir: &Path,
) -> Result<TorchComparison, Error> {
    let command = format!("{} torch_reference.py", torch.python.display());
    let refuse = |reason: &str| Error::Reference {
        command: command.clone(),
        reason: reason.to_string(),
    };
    if !matches!(policy.network(), Net::Diffusion(_)) {
        return Err(refuse("only the diffusion policy has a PyTorch reference"));
    }
    let io = |path: PathBuf| move |source| Error::Io { source, path };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    let cfg = reference.config();
    let net = serde_json::json!({ "policy": cfg.policy, "image_crop": cfg.image_crop });
    let net_path = dir.join("net.json");
    std::fs::write(&net_path, net.to_string()).map_err(io(net_path))?;
    let weights = dir.join("model.safetensors");
    reference
        .var_store()
        .save(&weights)
        .map_err(Error::torch(format!("writing {weights:?}")))?;
    let (h, d) = (cfg.policy.horizon, cfg.policy.action_dim);
    let probe = Probe::new(reference, 7);
    let cpu = |t: &Tensor| t.to_device(Device::Cpu);
    let inputs = dir.join("inputs.safetensors");
    Tensor::write_safetensors(
        &[
            ("chest", &cpu(&probe.chest)),
            ("hand", &cpu(&probe.hand)),
            ("state", &cpu(&probe.state)),
            ("delta", &cpu(&probe.delta)),
            ("noise", &cpu(&probe.noise)),
        ],
        &inputs,
    )
    .map_err(Error::torch(format!("writing {inputs:?}")))?;
    let run = |p: &Policy| {
        p.sample_normalised_from(
            &probe.chest,
            &probe.hand,
            &probe.state,
            &probe.delta,
            &probe.noise,
        )
    };
    let _ = run(policy);
    let mut mumi_ms = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        let x = run(policy);
        let _ = x.sum(Kind::Float).double_value(&[]);
        mumi_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let ours = run(policy).to_device(Device::Cpu);
    let ours_f32 = run(reference).to_device(Device::Cpu);

    let script = dir.join("torch_reference.py");
    std::fs::write(&script, TORCH_REFERENCE_PY).map_err(io(script.clone()))?;
    let threads = tch::get_num_threads();
    let mut cmd = std::process::Command::new(&torch.python);
    cmd.arg(&script).arg(dir).args([
        "--iters",
        &iters.to_string(),
        "--threads",
        &threads.to_string(),
    ]);
    if let Some(path) = &torch.pythonpath {
        cmd.env("PYTHONPATH", path);
    }
    let out = cmd
        .output()
        .map_err(|e| refuse(&format!("cannot start: {e}")))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: String = err
            .chars()
            .rev()
            .take(1200)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        return Err(refuse(&format!("{}: {}", out.status, tail.trim())));
    }
    let result = dir.join("torch.json");
    let text = std::fs::read_to_string(&result).map_err(io(result.clone()))?;
    let t: TorchOut =
        serde_json::from_str(&text).map_err(|e| refuse(&format!("{result:?}: {e}")))?;
    if t.chunk.len() as i64 != h * d {
        return Err(refuse(&format!(
            "its chunk has {} numbers, not {h} × {d}",
            t.chunk.len()
        )));
    }
    let theirs = Tensor::from_slice(&t.chunk).view([1, h, d]);
    let diff = |a: &Tensor| (a - &theirs).abs().max().double_value(&[]);
    let p50 = mumi_kinematics::quantile(&mumi_ms, 0.5).unwrap_or(f64::NAN);
    Ok(TorchComparison {
        torch_version: t.torch_version,
        threads: t.threads,
        iters,
        precision: policy.precision(),
        torch_p50_ms: t.p50_ms,
        torch_p95_ms: t.p95_ms,
        torch_encoder_ms: t.mean_encoder_ms,
        torch_denoise_ms: t.mean_denoise_ms,
        mumi_p50_ms: p50,
        mumi_p95_ms: mumi_kinematics::quantile(&mumi_ms, 0.95).unwrap_or(f64::NAN),
        speedup_p50: t.p50_ms / p50,
        f32_max_abs_diff_vs_torch: diff(&ours_f32),
        max_abs_diff_vs_torch: diff(&ours),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    /// The int8 difference is measured on the seeded probe: the same whatever the global
    /// generator drew before, zero for a policy against itself.
    #[test]
    fn a_precisions_difference_is_the_same_at_every_measure() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let f32 = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let int8 = f32.converted(Precision::Int8).unwrap();
        let first = max_diff(&int8, &f32);
        let _ = Tensor::rand([17], (Kind::Float, Device::Cpu));
        assert_eq!(max_diff(&int8, &f32), first);
        assert!(first > 0.0 && first.is_finite(), "{first}");
        assert_eq!(max_diff(&f32, &f32), 0.0);
    }
}
