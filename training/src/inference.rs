//! The policy as deployment uses it: a run's EMA weights loaded once, warm, and
//! [`Policy::predict`] from one observation (two JPEGs, the state and its one-step history)
//! to a chunk of `T_p` denormalised actions.
//!
//! Per call: both images decoded (on two threads), resized and centre-cropped exactly as in training; the
//! shared encoder runs once on both; the global condition's part of every FiLM projection is
//! computed once; then 10 DDIM steps whose FiLM step parts were computed at load time.
//! [`Precision::Bf16`] keeps the weights in bfloat16 (half the bytes every step reads; the
//! DDIM arithmetic stays f32).

use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use mumi_labeling::{Action, DIM, State, Stats};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor, nn};

use crate::batch::Batch;
use crate::config::TrainConfig;
use crate::dataset::{crop, decode_chw};
use crate::error::Error;
use crate::net::Net;
use crate::run::{MODEL_FILE, RunInfo};

/// Number format of the weights at inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats, as trained. Default.
    #[default]
    F32,
    /// bfloat16 weights and activations everywhere, f32 DDIM updates.
    Bf16,
    /// bfloat16 where it pays: the image encoder (large convolutions, AMX / AVX512-BF16), and
    /// the denoiser's convolutions run as GEMMs packed at load, on bf16 weights for the
    /// layers of at least [`LOW_PRECISION_MIN_WEIGHTS`](crate::unet::LOW_PRECISION_MIN_WEIGHTS)
    /// (at batch 1 they are bound by the weight bytes each DDIM step reads; half of f32's)
    /// and on their f32 weights for the smaller ones (whose bf16 call costs more than their
    /// bytes save). The denoiser's norms, activations, FiLM and the DDIM updates stay f32;
    /// ACT keeps its f32 decoder.
    Mixed,
    /// As [`Mixed`](Self::Mixed), with the large convolutions' weights quantised to int8 per
    /// output channel (a quarter of f32's bytes; bf16 activations, f32 results).
    Int8,
}

/// How a chunk is chosen when [`Policy::set_draws`] draws more than one per observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Consensus {
    /// The medoid: the sample with the least summed distance to the others (normalised
    /// actions, every step of the chunk). A drawn chunk, so it never averages two modes
    /// (reach left, reach right) into a path neither takes. Default.
    #[default]
    Medoid,
    /// The mean of the samples, step by step: the least spread, but across two modes a
    /// chunk between them.
    Mean,
    /// The mean of the samples nearest the plan the robot is executing: the policy returns
    /// every draw ([`Prediction::draws`]), and the executor keeps a share of them (half by
    /// default) whose rolled-out states lie nearest its current plan over the steps they
    /// share, then averages them (all of them when there is no plan yet). Bidirectional
    /// decoding's backward coherence (Liu et al. 2024): a chunk whose phase runs ahead of
    /// the plan (a retreat before the switch is pressed) is outvoted instead of being
    /// averaged in. Where no plan is known (offline evaluation) it is the mean.
    Coherent,
}

/// One observation, as the robot produces it.
#[derive(Debug, Clone)]
pub struct Observation<'a> {
    /// Body (chest) camera JPEG.
    pub chest_jpeg: &'a [u8],
    /// Wrist (hand) camera JPEG.
    pub hand_jpeg: &'a [u8],
    /// `s_t` (base relative to the episode's first pose; hand in the label set's frame).
    pub state: State,
    /// `Δs_{t-1}`: the action that led to `s_t`.
    pub delta_state: Action,
}

/// Where the time of one [`Policy::predict`] went, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PredictTiming {
    /// JPEG decoding, resizing, cropping.
    pub preprocess_ms: f64,
    /// The shared ResNet on both images and the global condition.
    pub encoder_ms: f64,
    /// The DDIM denoising steps (ACT: its whole forward pass).
    pub denoise_ms: f64,
}

/// A chunk and what it cost.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// `T_p` actions, denormalised.
    pub actions: Vec<Action>,
    /// Every draw, denormalised, when the consensus is [`Consensus::Coherent`] (its
    /// executor reduces them); empty otherwise.
    pub draws: Vec<Vec<Action>>,
    /// Time per part.
    pub timing: PredictTiming,
}

/// A loaded, warm policy.
pub struct Policy {
    vs: nn::VarStore,
    net: Net,
    step_films: Vec<Vec<Tensor>>,
    stats: Stats,
    cfg: TrainConfig,
    device: Device,
    precision: Precision,
    film_cache: bool,
    rng: Mutex<ChaCha8Rng>,
    /// Chunks drawn per observation and how one is chosen (1: the draw itself).
    draws: usize,
    consensus: Consensus,
}

impl Policy {
    /// Loads `RUN/model.safetensors` with the settings and statistics of `RUN/run.json`, and
    /// warms it up with one prediction.
    pub fn load(run: &Path, device: Device, precision: Precision) -> Result<Self, Error> {
        let info = RunInfo::read(run)?;
        let mut vs = nn::VarStore::new(device);
        let net = Net::new(&vs.root(), &info.config.policy, info.config.image_crop);
        let path = run.join(MODEL_FILE);
        vs.load(&path)
            .map_err(Error::torch(format!("loading {path:?}")))?;
        Ok(Self::ready(
            vs,
            net,
            info.stats,
            info.config,
            device,
            precision,
        ))
    }

    /// A policy of `cfg`'s network with seeded random weights (benchmarks of a preset with no
    /// run behind it), warmed up.
    pub fn untrained(
        cfg: &TrainConfig,
        stats: Stats,
        device: Device,
        precision: Precision,
    ) -> Self {
        tch::manual_seed(cfg.seed as i64);
        let vs = nn::VarStore::new(device);
        let net = Net::new(&vs.root(), &cfg.policy, cfg.image_crop);
        Self::ready(vs, net, stats, cfg.clone(), device, precision)
    }

    /// The same weights in another precision (convert from an f32 policy: converting down
    /// and back loses digits), warmed up.
    pub fn converted(&self, precision: Precision) -> Result<Self, Error> {
        self.rebuilt(self.cfg.clone(), precision)
    }

    /// The same weights sampling with `steps` DDIM steps instead of the run's (10 by
    /// default; evenly spaced over the `K` training steps), warmed up: the denoiser was
    /// trained on every `k`, so any count from 1 to `K` is a valid sampler, trading
    /// denoising passes for precision. An ACT policy, which does not denoise, is refused.
    pub fn with_inference_steps(&self, steps: usize) -> Result<Self, Error> {
        let train_steps = self.cfg.policy.schedule.train_steps;
        let reason = match &self.net {
            Net::Act(_) => Some("an ACT policy does not denoise".to_string()),
            Net::Diffusion(_) if steps == 0 || steps > train_steps => Some(format!(
                "must lie in 1..={train_steps} (the training steps)"
            )),
            Net::Diffusion(_) => None,
        };
        if let Some(reason) = reason {
            return Err(Error::InferenceSteps { steps, reason });
        }
        let mut cfg = self.cfg.clone();
        cfg.policy.schedule.inference_steps = steps;
        self.rebuilt(cfg, self.precision)
    }

    /// This policy's weights (as f32) in a network of `cfg`, at `precision`.
    fn rebuilt(&self, cfg: TrainConfig, precision: Precision) -> Result<Self, Error> {
        let mut vs = nn::VarStore::new(self.device);
        let net = Net::new(&vs.root(), &cfg.policy, cfg.image_crop);
        vs.copy(&self.vs)
            .map_err(Error::torch("copying the weights"))?;
        vs.set_kind(Kind::Float);
        let mut policy = Self::ready(vs, net, self.stats.clone(), cfg, self.device, precision);
        policy.set_draws(self.draws, self.consensus);
        Ok(policy)
    }

    /// Whether this machine computes bfloat16 natively: `Some(true)` with AVX512-BF16 (AMX
    /// CPUs have it too) or a CUDA device, `Some(false)` on an x86-64 CPU without it (there
    /// libtorch converts every bf16 operand, and [`Precision::Mixed`] and
    /// [`Precision::Int8`] run many times slower than f32: on a 2-core AVX2 EPYC the fast
    /// preset's encoder took 2.8 s in bf16 against 0.1 s in f32), `None` where unknown.
    pub fn native_bf16(device: Device) -> Option<bool> {
        if device.is_cuda() {
            return Some(true);
        }
        #[cfg(target_arch = "x86_64")]
        {
            Some(std::arch::is_x86_feature_detected!("avx512bf16"))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            None
        }
    }

    fn ready(
        mut vs: nn::VarStore,
        mut net: Net,
        stats: Stats,
        cfg: TrainConfig,
        device: Device,
        precision: Precision,
    ) -> Self {
        vs.freeze();
        if precision != Precision::F32 && Self::native_bf16(device) == Some(false) {
            tracing::warn!(
                ?precision,
                "this CPU has no native bfloat16 (no AVX512-BF16): bf16 kernels are emulated \
                 here and run slower than f32; use --precision f32, or --budget-ms to choose \
                 by measurement"
            );
        }
        match precision {
            Precision::F32 => {}
            Precision::Bf16 => vs.bfloat16(),
            Precision::Mixed | Precision::Int8 => {
                let mut encoder = vs.root() / "encoder";
                encoder.bfloat16();
                let packed = match precision {
                    Precision::Int8 => Kind::Int8,
                    _ => Kind::BFloat16,
                };
                if let Net::Diffusion(d) = &mut net {
                    tch::no_grad(|| d.pack_denoiser(packed));
                }
            }
        }
        let step_films = match &net {
            Net::Diffusion(d) => d.prepare_steps(device),
            Net::Act(_) => Vec::new(),
        };
        let policy = Self {
            vs,
            net,
            step_films,
            stats,
            cfg,
            device,
            precision,
            film_cache: true,
            rng: Mutex::new(ChaCha8Rng::seed_from_u64(0)),
            draws: 1,
            consensus: Consensus::Medoid,
        };
        policy.warm_up();
        policy
    }

    /// One prediction on blank inputs: libtorch's first calls allocate and pick kernels.
    fn warm_up(&self) {
        let c = self.cfg.image_crop;
        let img = Tensor::zeros([1, 3, c, c], (Kind::Float, self.device));
        let zero = Tensor::zeros([1, DIM as i64], (Kind::Float, self.device));
        let _ = self.sample_normalised(&img, &img, &zero, &zero);
    }

    /// The training settings the weights came with.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// The normalisation statistics.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The weights' number format.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The network (for offline evaluation).
    pub fn network(&self) -> &Net {
        &self.net
    }

    /// The device it runs on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Whether the FiLM step projections are cached (see [`Self::set_film_cache`]).
    pub fn film_cache(&self) -> bool {
        self.film_cache
    }

    /// The var store (parameter counts, dtype checks).
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Draws `draws` chunks per observation (one batch through the denoiser, from
    /// independent noise; the condition computed once) and returns the one `consensus` picks.
    /// A diffusion policy's chunk is one draw from what it learned; several drawn together
    /// and reduced trade denoiser work (a batch: at batch 1 the denoiser is bound by its
    /// weight bytes, so a few samples cost little more than one) for less spread between
    /// chunks. `draws` 1 (the default) is the plain draw. An ACT policy, deterministic,
    /// ignores it.
    pub fn set_draws(&mut self, draws: usize, consensus: Consensus) {
        self.draws = draws.max(1);
        self.consensus = consensus;
    }

    /// Chunks drawn per observation ([`Self::set_draws`]).
    pub fn draws(&self) -> usize {
        self.draws
    }

    /// Seeds the sampler's noise.
    pub fn seed(&self, seed: u64) {
        if let Ok(mut rng) = self.rng.lock() {
            *rng = ChaCha8Rng::seed_from_u64(seed);
        }
    }

    /// A normalised chunk `(batch, horizon, 11)` for preprocessed inputs: images `(batch, 3,
    /// crop, crop)` in `[0, 1]`, normalised state and history `(batch, 11)`.
    pub fn sample_normalised(
        &self,
        chest: &Tensor,
        hand: &Tensor,
        state: &Tensor,
        delta_state: &Tensor,
    ) -> Tensor {
        tch::no_grad(|| {
            self.chunk(&Batch {
                chest,
                hand,
                state,
                delta_state,
            })
            .0
        })
    }

    /// [`sample_normalised`](Self::sample_normalised) from the given initial noise `(batch,
    /// horizon, 11)` instead of the policy's generator (comparisons against another
    /// implementation of the same network). An ACT policy, which draws no noise, ignores it.
    pub fn sample_normalised_from(
        &self,
        chest: &Tensor,
        hand: &Tensor,
        state: &Tensor,
        delta_state: &Tensor,
        noise: &Tensor,
    ) -> Tensor {
        let obs = Batch {
            chest,
            hand,
            state,
            delta_state,
        };
        tch::no_grad(|| match &self.net {
            Net::Diffusion(d) => {
                let cond = d.condition(&obs);
                if self.film_cache {
                    d.sample_prepared(&cond, &self.step_films, noise)
                } else {
                    d.sample_given_condition(&cond, noise)
                }
            }
            Net::Act(a) => a.predict(&obs),
        })
    }

    /// Turns the FiLM split off (every step projects `[step ; condition]` whole, as the
    /// training graph does) or on (the default), to measure what it saves.
    pub fn set_film_cache(&mut self, on: bool) {
        self.film_cache = on;
    }

    /// Initial DDIM noise from the policy's own seeded generator (not libtorch's global one,
    /// which other threads share), so a seed fixes a policy's chunks.
    fn noise(&self, batch: i64) -> Tensor {
        let n = (batch * self.cfg.policy.horizon * self.cfg.policy.action_dim) as usize;
        let values: Vec<f32> = match self.rng.lock() {
            Ok(mut rng) => (0..n).map(|_| StandardNormal.sample(&mut *rng)).collect(),
            Err(_) => vec![0.0; n],
        };
        Tensor::from_slice(&values)
            .view([batch, self.cfg.policy.horizon, self.cfg.policy.action_dim])
            .to_device(self.device)
    }

    /// The chunk of one batch of preprocessed observations: the encoder once, then the
    /// denoiser (diffusion) or the decoder (ACT). Returns it, every draw `(batch, draws,
    /// horizon, dim)` when the consensus is [`Consensus::Coherent`], and when the encoder
    /// finished.
    fn chunk(&self, obs: &Batch) -> (Tensor, Option<Tensor>, Instant) {
        match &self.net {
            Net::Diffusion(d) => {
                let cond = d.condition(obs);
                // Finish the encoder before timing the denoiser.
                let _ = cond.sum(Kind::Float).double_value(&[]);
                let t = Instant::now();
                let batch = cond.size()[0];
                let n = self.draws as i64;
                // Sample j of observation b is row b·n + j.
                let cond = if n > 1 {
                    cond.repeat_interleave_self_int(n, 0, None)
                } else {
                    cond
                };
                let noise = self.noise(batch * n);
                let x = if self.film_cache {
                    d.sample_prepared(&cond, &self.step_films, &noise)
                } else {
                    d.sample_given_condition(&cond, &noise)
                };
                let all = (n > 1 && self.consensus == Consensus::Coherent).then(|| {
                    let shape = x.size();
                    x.view([batch, n, shape[1], shape[2]])
                });
                (reduce_samples(&x, batch, n, self.consensus), all, t)
            }
            // One pass: encoder and decoder are timed together, as the denoising part.
            Net::Act(a) => {
                let t = Instant::now();
                (a.predict(obs), None, t)
            }
        }
    }

    /// Both cameras' images as `[1, 3, crop, crop]` tensors, decoded and resized on two
    /// threads at once (the JPEG decode is the larger part of the preprocessing, and the
    /// network's threads are idle while it runs).
    fn images(&self, obs: &Observation) -> Result<(Tensor, Tensor), Error> {
        let size = self.cfg.image_resize;
        let (chest, hand) = rayon::join(
            || decode_chw(obs.chest_jpeg, size),
            || decode_chw(obs.hand_jpeg, size),
        );
        let tensor = |chw: Result<Vec<u8>, String>, camera: &str| -> Result<Tensor, Error> {
            let chw = chw.map_err(|reason| Error::Observation {
                reason: format!("{camera} image: {reason}"),
            })?;
            let t = Tensor::from_slice(&chw).view([1, 3, size, size]);
            Ok(crop(&t, self.cfg.image_crop, None).to_device(self.device))
        };
        Ok((tensor(chest, "chest")?, tensor(hand, "hand")?))
    }

    fn row(&self, v: &[f64; DIM]) -> Tensor {
        let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        Tensor::from_slice(&f)
            .view([1, DIM as i64])
            .to_device(self.device)
    }

    /// A normalised chunk `(1, horizon, dim)` as actions, denormalised with the run's
    /// statistics (an action the codec refuses holds the gripper at `gripper`).
    fn denormalised(&self, chunk: &Tensor, gripper: f64) -> Result<Vec<Action>, Error> {
        let flat: Vec<f32> = Vec::try_from(chunk.to_device(Device::Cpu).flatten(0, -1))
            .map_err(Error::torch("reading the chunk"))?;
        Ok(flat
            .chunks_exact(DIM)
            .map(|c| {
                let n: [f64; DIM] = std::array::from_fn(|d| f64::from(c[d]));
                Action::from_slice(&self.stats.action.denormalize(&n))
                    .unwrap_or(Action::hold(gripper))
            })
            .collect())
    }

    /// The chunk of `T_p` actions for one observation, denormalised with the run's
    /// statistics.
    pub fn predict(&self, obs: &Observation) -> Result<Prediction, Error> {
        let t0 = Instant::now();
        let (chest, hand) = self.images(obs)?;
        let state = self.row(&self.stats.state.normalize(&obs.state.to_vec()));
        let delta = self.row(&self.stats.delta_state.normalize(&obs.delta_state.to_vec()));
        let t1 = Instant::now();
        let (chunk, all, t2) = tch::no_grad(|| {
            self.chunk(&Batch {
                chest: &chest,
                hand: &hand,
                state: &state,
                delta_state: &delta,
            })
        });
        let actions = self.denormalised(&chunk, obs.state.gripper)?;
        let draws = match all {
            Some(all) => (0..all.size()[1])
                .map(|j| self.denormalised(&all.select(1, j), obs.state.gripper))
                .collect::<Result<_, _>>()?,
            None => Vec::new(),
        };
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(Prediction {
            actions,
            draws,
            timing: PredictTiming {
                preprocess_ms: ms(t0, t1),
                encoder_ms: ms(t1, t2),
                denoise_ms: ms(t2, t3),
            },
        })
    }
}

/// `x` `(batch · n, horizon, dim)`, `n` samples per observation in a row, reduced to
/// `(batch, horizon, dim)` by `consensus`.
fn reduce_samples(x: &Tensor, batch: i64, n: i64, consensus: Consensus) -> Tensor {
    if n == 1 {
        return x.shallow_clone();
    }
    let shape = x.size();
    let (h, d) = (shape[1], shape[2]);
    let x = x.view([batch, n, h, d]);
    match consensus {
        Consensus::Mean | Consensus::Coherent => x.mean_dim(1, false, Kind::Float),
        Consensus::Medoid => {
            let flat = x.view([batch, n, h * d]);
            // (batch, n, n) distances; the row with the least sum.
            let dist = (flat.unsqueeze(2) - flat.unsqueeze(1))
                .square()
                .sum_dim_intlist(-1, false, Kind::Float)
                .sqrt();
            let pick = dist.sum_dim_intlist(2, false, Kind::Float).argmin(1, false);
            let index = pick.view([batch, 1, 1, 1]).expand([batch, 1, h, d], false);
            x.gather(1, &index, false).view([batch, h, d])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::unit_stats;
    use crate::config::Preset;

    /// Three samples drawn together are the three a plain policy draws one after the other
    /// from the same seed (the noise comes from one stream in order); the medoid is one of
    /// them, the one nearest the other two, and the mean their mean.
    #[test]
    fn several_draws_reduce_to_their_medoid_or_mean() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let mut p = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let c = cfg.image_crop;
        tch::manual_seed(3);
        let img = Tensor::rand([1, 3, c, c], (Kind::Float, Device::Cpu));
        let s = Tensor::rand([1, DIM as i64], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        p.seed(11);
        let draws: Vec<Tensor> = (0..3)
            .map(|_| p.sample_normalised(&img, &img, &s, &s))
            .collect();
        let dist =
            |a: &Tensor, b: &Tensor| (a - b).square().sum(Kind::Float).sqrt().double_value(&[]);
        let sums: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| dist(&draws[i], &draws[j])).sum())
            .collect();
        let medoid = (0..3).min_by(|&i, &j| sums[i].total_cmp(&sums[j])).unwrap();
        assert!(dist(&draws[0], &draws[1]) > 1e-3, "the draws differ");
        let max_diff = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]);
        p.set_draws(3, Consensus::Medoid);
        p.seed(11);
        let m = p.sample_normalised(&img, &img, &s, &s);
        assert_eq!(m.size(), draws[0].size());
        assert!(max_diff(&m, &draws[medoid]) < 1e-4, "medoid {medoid}");
        p.set_draws(3, Consensus::Mean);
        p.seed(11);
        let mean = p.sample_normalised(&img, &img, &s, &s);
        let want = (&draws[0] + &draws[1] + &draws[2]) / 3.0;
        assert!(max_diff(&mean, &want) < 1e-4);
        // Two observations at once reduce each its own three.
        let img2 = Tensor::cat(&[&img, &img.flip([3])], 0);
        let s2 = Tensor::cat(&[&s, &s], 0);
        p.set_draws(3, Consensus::Medoid);
        assert_eq!(
            p.sample_normalised(&img2, &img2, &s2, &s2).size(),
            [2, cfg.policy.horizon, DIM as i64]
        );
    }

    /// Another DDIM step count keeps the weights: the run's own count gives the same chunk,
    /// another count another one; a count outside 1..=K, or an ACT policy, is refused.
    #[test]
    fn inference_steps_can_be_changed_at_load() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let p = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let c = cfg.image_crop;
        tch::manual_seed(5);
        let img = Tensor::rand([1, 3, c, c], (Kind::Float, Device::Cpu));
        let s = Tensor::rand([1, DIM as i64], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let d = Tensor::zeros([1, DIM as i64], (Kind::Float, Device::Cpu));
        let chunk = |p: &Policy| {
            p.seed(9);
            p.sample_normalised(&img, &img.flip([3]), &s, &d)
        };
        let own = cfg.policy.schedule.inference_steps;
        let same = p.with_inference_steps(own).unwrap();
        let diff = (chunk(&same) - chunk(&p)).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
        let five = p.with_inference_steps(5).unwrap();
        assert_eq!(five.config().policy.schedule.inference_steps, 5);
        let diff = (chunk(&five) - chunk(&p)).abs().max().double_value(&[]);
        assert!(diff > 1e-4, "{diff}");
        for bad in [0, cfg.policy.schedule.train_steps + 1] {
            let e = p.with_inference_steps(bad).err().map(|e| e.to_string());
            assert!(e.is_some_and(|e| e.contains("1..=")), "{bad}");
        }
        let act = Policy::untrained(
            &Preset::ActTiny.config(),
            unit_stats(),
            Device::Cpu,
            Precision::F32,
        );
        let e = act.with_inference_steps(5).err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("ACT")));
    }

    /// bf16 and int8 change chunks by at most a stated tolerance of the f32 result (same
    /// weights, same noise): 0.1 (5 % of the normalised range) for the mixed and int8
    /// precisions, 0.2 for bf16 everywhere.
    #[test]
    fn lower_precision_stays_within_tolerance_of_f32() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let f32p = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let c = cfg.image_crop;
        tch::manual_seed(11);
        let img = Tensor::rand([2, 3, c, c], (Kind::Float, Device::Cpu));
        let s = Tensor::rand([2, DIM as i64], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let d = Tensor::zeros([2, DIM as i64], (Kind::Float, Device::Cpu));
        f32p.seed(3);
        let want = f32p.sample_normalised(&img, &img.flip([3]), &s, &d);
        for (precision, tol) in [
            (Precision::Mixed, 0.1),
            (Precision::Int8, 0.1),
            (Precision::Bf16, 0.2),
        ] {
            let p = f32p.converted(precision).unwrap();
            p.seed(3);
            let got = p.sample_normalised(&img, &img.flip([3]), &s, &d);
            let diff = (got - &want).abs().max().double_value(&[]);
            assert!(diff < tol, "{precision:?}: max |Δ| {diff}");
        }
    }

    #[test]
    fn predict_gives_a_denormalised_chunk_and_names_bad_images() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let p = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let state = State::from_slice(&[0.0, 0.0, 0.0, 0.2, 0.1, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0])
            .expect("11 numbers");
        let bad = Observation {
            chest_jpeg: b"not a jpeg",
            hand_jpeg: b"not a jpeg",
            state,
            delta_state: Action::hold(1.0),
        };
        let e = p.predict(&bad).unwrap_err().to_string();
        assert!(e.contains("chest image"), "{e}");
        let mut img = opencv::core::Vector::<u8>::new();
        let mat = opencv::core::Mat::new_rows_cols_with_default(
            40,
            64,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(128.0),
        )
        .expect("a grey image");
        opencv::imgcodecs::imencode(".jpg", &mat, &mut img, &opencv::core::Vector::new())
            .expect("encodes");
        let obs = Observation {
            chest_jpeg: img.as_slice(),
            hand_jpeg: img.as_slice(),
            ..bad
        };
        let out = p.predict(&obs).unwrap();
        assert_eq!(out.actions.len(), 16);
        // Unit statistics: denormalised = normalised, clipped to [-1, 1].
        assert!(out.actions.iter().all(|a| a.base.x_m.abs() <= 1.0 + 1e-6));
        assert!(out.timing.denoise_ms > 0.0);
        assert!(out.draws.is_empty(), "reduced by the policy");
        // The coherent consensus hands every draw over, their mean as the chunk.
        let mut p = p;
        p.set_draws(3, Consensus::Coherent);
        let out = p.predict(&obs).unwrap();
        assert_eq!(out.draws.len(), 3);
        assert!(out.draws.iter().all(|d| d.len() == 16));
        let numbers = |a: &[Action]| a.iter().flat_map(|x| x.to_vec()).collect::<Vec<f64>>();
        let (d0, d1, d2) = (
            numbers(&out.draws[0]),
            numbers(&out.draws[1]),
            numbers(&out.draws[2]),
        );
        assert!(
            d0.iter().zip(&d1).any(|(a, b)| (a - b).abs() > 1e-4),
            "the draws differ"
        );
        // The base and gripper numbers (not the renormalised quaternion) are the mean.
        let chunk = numbers(&out.actions);
        for k in (0..16).flat_map(|t| [t * DIM, t * DIM + 1, t * DIM + DIM - 1]) {
            let mean = (d0[k] + d1[k] + d2[k]) / 3.0;
            assert!(
                (chunk[k] - mean).abs() < 1e-5,
                "{k}: {} against {mean}",
                chunk[k]
            );
        }
    }
}
