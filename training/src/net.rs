//! A policy network of either kind — the cross-view diffusion policy or the ACT baseline —
//! behind one type, as training, evaluation and inference use it.

use tch::{Tensor, nn};

use crate::act::Act;
use crate::batch::Batch;
use crate::config::{ModelKind, PolicyConfig, TrainConfig};
use crate::policy::DiffusionPolicy;

/// A policy network of either kind, as training, evaluation and inference use it.
pub enum Net {
    /// The cross-view diffusion policy.
    Diffusion(Box<DiffusionPolicy>),
    /// The ACT baseline.
    Act(Box<Act>),
}

impl Net {
    /// The network `cfg` names, for `crop`² images, under `p`.
    pub fn new(p: &nn::Path, cfg: &PolicyConfig, crop: i64) -> Self {
        match cfg.model {
            ModelKind::Diffusion => Net::Diffusion(Box::new(DiffusionPolicy::new(p, cfg))),
            ModelKind::Act => Net::Act(Box::new(Act::new(p, cfg, crop))),
        }
    }

    /// The training loss of chunks with masks.
    pub fn loss(&self, obs: &Batch, chunks: &Tensor, mask: &Tensor) -> Tensor {
        match self {
            Net::Diffusion(d) => d.loss(obs, chunks, mask),
            Net::Act(a) => a.loss(obs, chunks, mask),
        }
    }

    /// Normalised chunks for observations: DDIM from `noise` (diffusion) or the decoder at
    /// the prior's mean (ACT, which ignores `noise`).
    pub fn sample(&self, obs: &Batch, noise: &Tensor) -> Tensor {
        match self {
            Net::Diffusion(d) => d.sample(obs, noise),
            Net::Act(a) => a.predict(obs),
        }
    }

    /// Initial noise of a chunk batch from libtorch's generator.
    pub fn noise(&self, batch: i64, device: tch::Device) -> Tensor {
        match self {
            Net::Diffusion(d) => d.noise(batch, device),
            Net::Act(a) => a.zeros(batch, device),
        }
    }
}

/// The network on a var store, built the same way for training, EMA and inference.
pub(crate) fn network(vs: &nn::VarStore, cfg: &TrainConfig) -> Net {
    Net::new(&vs.root(), &cfg.policy, cfg.image_crop)
}
