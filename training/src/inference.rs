//! The policy as deployment uses it: a run's EMA weights loaded once, warm, and
//! [`Policy::predict`] from one observation (two JPEGs, the state and its one-step history)
//! to a chunk of `T_p` denormalised actions.
//!
//! Per call: both images decoded, resized and centre-cropped exactly as in training; the
//! shared encoder runs once on both; the global condition's part of every FiLM projection is
//! computed once; then 10 DDIM steps whose FiLM step parts were computed at load time.
//! [`Precision::Bf16`] keeps the weights in bfloat16 (half the bytes every step reads; the
//! DDIM arithmetic stays f32).

use std::path::Path;
use std::time::Instant;

use mumi_labeling::{Action, DIM, State, Stats};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor, nn};

use crate::config::TrainConfig;
use crate::dataset::{crop, decode_chw};
use crate::error::Error;
use crate::policy::{Batch, DiffusionPolicy};
use crate::run::{MODEL_FILE, RunInfo};

/// Number format of the weights at inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats, as trained. Default.
    #[default]
    F32,
    /// bfloat16 weights and activations, f32 DDIM updates.
    Bf16,
}

impl Precision {
    /// `f32` or `bf16`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "f32" => Some(Self::F32),
            "bf16" => Some(Self::Bf16),
            _ => None,
        }
    }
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
    /// The DDIM denoising steps.
    pub denoise_ms: f64,
}

/// A chunk and what it cost.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// `T_p` actions, denormalised.
    pub actions: Vec<Action>,
    /// Time per part.
    pub timing: PredictTiming,
}

/// A loaded, warm policy.
pub struct Policy {
    vs: nn::VarStore,
    net: DiffusionPolicy,
    step_films: Vec<Vec<Tensor>>,
    stats: Stats,
    cfg: TrainConfig,
    device: Device,
    precision: Precision,
}

impl Policy {
    /// Loads `RUN/model.safetensors` with the settings and statistics of `RUN/run.json`, and
    /// warms it up with one prediction.
    pub fn load(run: &Path, device: Device, precision: Precision) -> Result<Self, Error> {
        let info = RunInfo::read(run)?;
        let mut vs = nn::VarStore::new(device);
        let net = DiffusionPolicy::new(&vs.root(), &info.config.policy);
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
        let net = DiffusionPolicy::new(&vs.root(), &cfg.policy);
        Self::ready(vs, net, stats, cfg.clone(), device, precision)
    }

    fn ready(
        mut vs: nn::VarStore,
        net: DiffusionPolicy,
        stats: Stats,
        cfg: TrainConfig,
        device: Device,
        precision: Precision,
    ) -> Self {
        vs.freeze();
        if precision == Precision::Bf16 {
            vs.bfloat16();
        }
        let step_films = net.prepare_steps(device);
        let policy = Self {
            vs,
            net,
            step_films,
            stats,
            cfg,
            device,
            precision,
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
    pub fn network(&self) -> &DiffusionPolicy {
        &self.net
    }

    /// The var store (parameter counts, dtype checks).
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Seeds the sampler's noise.
    pub fn seed(&self, seed: u64) {
        tch::manual_seed(seed as i64);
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
            let cond = self.net.condition(&Batch {
                chest,
                hand,
                state,
                delta_state,
            });
            self.net.sample_prepared(&cond, &self.step_films)
        })
    }

    fn image(&self, jpeg: &[u8], camera: &str) -> Result<Tensor, Error> {
        let size = self.cfg.image_resize;
        let chw = decode_chw(jpeg, size).map_err(|reason| Error::Observation {
            reason: format!("{camera} image: {reason}"),
        })?;
        let t = Tensor::from_slice(&chw).view([1, 3, size, size]);
        Ok(crop(&t, self.cfg.image_crop, None).to_device(self.device))
    }

    fn row(&self, v: &[f64; DIM]) -> Tensor {
        let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        Tensor::from_slice(&f)
            .view([1, DIM as i64])
            .to_device(self.device)
    }

    /// The chunk of `T_p` actions for one observation, denormalised with the run's
    /// statistics.
    pub fn predict(&self, obs: &Observation) -> Result<Prediction, Error> {
        let t0 = Instant::now();
        let chest = self.image(obs.chest_jpeg, "chest")?;
        let hand = self.image(obs.hand_jpeg, "hand")?;
        let state = self.row(&self.stats.state.normalize(&obs.state.to_vec()));
        let delta = self.row(&self.stats.delta_state.normalize(&obs.delta_state.to_vec()));
        let t1 = Instant::now();
        let (chunk, t2) = tch::no_grad(|| {
            let cond = self.net.condition(&Batch {
                chest: &chest,
                hand: &hand,
                state: &state,
                delta_state: &delta,
            });
            // Finish the encoder before timing the denoiser.
            let _ = cond.sum(Kind::Float).double_value(&[]);
            let t2 = Instant::now();
            (self.net.sample_prepared(&cond, &self.step_films), t2)
        });
        let flat: Vec<f32> = Vec::try_from(chunk.to_device(Device::Cpu).flatten(0, -1))
            .map_err(Error::torch("reading the chunk"))?;
        let t3 = Instant::now();
        let actions = flat
            .chunks_exact(DIM)
            .map(|c| {
                let n: [f64; DIM] = std::array::from_fn(|d| f64::from(c[d]));
                Action::from_slice(&self.stats.action.denormalize(&n))
                    .unwrap_or(Action::hold(obs.state.gripper))
            })
            .collect();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(Prediction {
            actions,
            timing: PredictTiming {
                preprocess_ms: ms(t0, t1),
                encoder_ms: ms(t1, t2),
                denoise_ms: ms(t2, t3),
            },
        })
    }
}
