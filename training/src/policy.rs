//! The cross-view diffusion policy (paper §IV-B): one ResNet-18-GN shared by the chest and
//! hand images; their pooled features concatenated with the normalised state `s_t` and the
//! one-step history `Δs_{t-1}` form the global condition of the FiLM U-Net, which predicts the
//! noise of a normalised action chunk. Training minimises `‖ε − ε_θ(a^k, k, o_t)‖²` over the
//! valid steps of a chunk; inference runs DDIM from Gaussian noise.
//!
//! Shapes: images `(batch, 3, h, w)` in `[0, 1]`; state and history `(batch, 11)`; chunks
//! `(batch, horizon, 11)`; masks `(batch, horizon)`.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor, nn};

use crate::resnet::{EncoderShape, Pooling, ResNet18Gn};
use crate::schedule::{Schedule, ScheduleConfig};
use crate::unet::{ConditionalUnet1d, UnetConfig};

/// The policy's network settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// The denoiser. Default [`UnetConfig::default`].
    pub unet: UnetConfig,
    /// The diffusion schedule. Default [`ScheduleConfig::default`].
    pub schedule: ScheduleConfig,
    /// Action chunk length `T_p`. Default 16.
    pub horizon: i64,
    /// Action and state width. Default 11.
    pub action_dim: i64,
    /// Channels after the encoder's stem: 64 is ResNet-18 (512 features); the tiny preset
    /// narrows it. Default 64.
    pub encoder_width: i64,
    /// Whether the encoder's stem max-pools (ResNet-18's does; without, the last feature map
    /// is twice as fine, for small images). Default true.
    #[serde(default = "yes")]
    pub encoder_stem_maxpool: bool,
    /// How the encoder's last feature map is pooled. Default `avg` (the paper's);
    /// `{ spatial_softmax = { keypoints = K } }` keeps where things are in the image.
    #[serde(default)]
    pub encoder_pooling: Pooling,
    /// Whether the base pose of `s_t` (relative to the episode's start) is an input. Trials
    /// start anywhere within 10 cm and ±15°, so the pose relative to the start does not say
    /// where the robot is in the room: without it the policy reads that from the images.
    /// Default true (the paper's `s_t`).
    #[serde(default = "yes")]
    pub state_base_input: bool,
    /// Whether `Δs_{t-1}` is an input. The previous step's motion predicts the next one so
    /// well in smooth demonstrations that a network can copy it instead of reading the
    /// images (the "copycat" problem of behaviour cloning with history). Default true (the
    /// paper's observation).
    #[serde(default = "yes")]
    pub delta_state_input: bool,
    /// The model: `diffusion` (the paper's) or `act` (the baseline). Default diffusion.
    pub model: ModelKind,
    /// ACT's settings (with `model = "act"`).
    pub act: crate::act::ActConfig,
}

fn yes() -> bool {
    true
}

impl PolicyConfig {
    /// `s_t` as the network takes it: the normalised state with the base pose zeroed when it
    /// is not an input.
    pub fn state_input(&self, state: &Tensor) -> Tensor {
        let state = state.to_kind(Kind::Float);
        if self.state_base_input {
            return state;
        }
        let dim = state.size().last().copied().unwrap_or(0);
        let keep = Tensor::ones([dim], (Kind::Float, state.device()));
        let _ = keep.narrow(0, 0, 3.min(dim)).fill_(0.0);
        state * keep
    }

    /// `Δs_{t-1}` as the network takes it: zeroed when it is not an input.
    pub fn delta_state_input(&self, delta_state: &Tensor) -> Tensor {
        let d = delta_state.to_kind(Kind::Float);
        if self.delta_state_input {
            d
        } else {
            d.zeros_like()
        }
    }

    /// The encoder's shape.
    pub fn encoder_shape(&self) -> EncoderShape {
        EncoderShape {
            width: self.encoder_width,
            stem_maxpool: self.encoder_stem_maxpool,
            pooling: self.encoder_pooling,
        }
    }
}

/// Which policy network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The cross-view diffusion policy.
    #[default]
    Diffusion,
    /// The ACT baseline.
    Act,
}

/// A policy network of either kind, as training, evaluation and inference use it.
pub enum Net {
    /// The cross-view diffusion policy.
    Diffusion(Box<DiffusionPolicy>),
    /// The ACT baseline.
    Act(Box<crate::act::Act>),
}

impl Net {
    /// The network `cfg` names, for `crop`² images, under `p`.
    pub fn new(p: &nn::Path, cfg: &PolicyConfig, crop: i64) -> Self {
        match cfg.model {
            ModelKind::Diffusion => Net::Diffusion(Box::new(DiffusionPolicy::new(p, cfg))),
            ModelKind::Act => Net::Act(Box::new(crate::act::Act::new(p, cfg, crop))),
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

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            unet: UnetConfig::default(),
            schedule: ScheduleConfig::default(),
            horizon: 16,
            action_dim: 11,
            encoder_width: 64,
            encoder_stem_maxpool: true,
            encoder_pooling: Pooling::Avg,
            state_base_input: true,
            delta_state_input: true,
            model: ModelKind::Diffusion,
            act: crate::act::ActConfig::default(),
        }
    }
}

/// One batch of observations (and, for training, target chunks).
pub struct Batch<'a> {
    /// Chest images.
    pub chest: &'a Tensor,
    /// Hand images.
    pub hand: &'a Tensor,
    /// Normalised `s_t`.
    pub state: &'a Tensor,
    /// Normalised `Δs_{t-1}`.
    pub delta_state: &'a Tensor,
}

/// The policy network.
pub struct DiffusionPolicy {
    encoder: ResNet18Gn,
    unet: ConditionalUnet1d,
    schedule: Schedule,
    cfg: PolicyConfig,
}

impl DiffusionPolicy {
    /// The network under `p` (weights named `encoder/…`, `unet/…`).
    pub fn new(p: &nn::Path, cfg: &PolicyConfig) -> Self {
        let encoder = ResNet18Gn::with_shape(&(p / "encoder"), cfg.encoder_shape());
        let cond = 2 * encoder.features() + 2 * cfg.action_dim;
        Self {
            encoder,
            unet: ConditionalUnet1d::new(&(p / "unet"), &cfg.unet, cfg.action_dim, cond),
            schedule: Schedule::new(&cfg.schedule),
            cfg: cfg.clone(),
        }
    }

    /// The schedule.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// The global condition `[f(I_c) ; f(I_h) ; s_t ; Δs_{t-1}]`, `(batch, 2·512 + 22)`: the
    /// shared encoder sees both images in one pass.
    pub fn condition(&self, obs: &Batch) -> Tensor {
        let batch = obs.chest.size()[0];
        // The encoder runs in its weights' kind; the condition is f32.
        let features = self
            .encoder
            .forward(&Tensor::cat(&[obs.chest, obs.hand], 0))
            .to_kind(Kind::Float);
        let (chest, hand) = (
            features.narrow(0, 0, batch),
            features.narrow(0, batch, batch),
        );
        Tensor::cat(
            &[
                chest,
                hand,
                self.cfg.state_input(obs.state),
                self.cfg.delta_state_input(obs.delta_state),
            ],
            1,
        )
    }

    /// The ε-prediction loss of normalised target chunks `(batch, horizon, dim)` with their
    /// validity masks `(batch, horizon)`: a random step per sample, Gaussian noise, the mean
    /// squared error over valid steps.
    pub fn loss(&self, obs: &Batch, chunks: &Tensor, mask: &Tensor) -> Tensor {
        self.loss_given_condition(&self.condition(obs), chunks, mask)
    }

    /// [`loss`](Self::loss) for a global condition already computed.
    pub fn loss_given_condition(&self, cond: &Tensor, chunks: &Tensor, mask: &Tensor) -> Tensor {
        let (batch, _horizon, _dim) = chunks.size3().unwrap_or((0, 0, 0));
        let device = chunks.device();
        let k = Tensor::randint(
            self.schedule.train_steps() as i64,
            [batch],
            (Kind::Int64, device),
        );
        let noise = chunks.randn_like();
        let ac = Tensor::from_slice(
            &self
                .schedule
                .alphas_cumprod
                .iter()
                .map(|&a| a as f32)
                .collect::<Vec<_>>(),
        )
        .to_device(device);
        let a = ac.index_select(0, &k).view([batch, 1, 1]);
        let noisy = chunks * a.sqrt() + &noise * a.neg().g_add_scalar(1.0).sqrt();
        let pred = self.unet.forward(&noisy, &k, cond);
        let m = mask.to_kind(Kind::Float).unsqueeze(-1);
        let err = (pred - noise).square() * &m;
        err.sum(Kind::Float) / (m.sum(Kind::Float) * chunks.size()[2] as f64).clamp_min(1.0)
    }

    /// Gaussian noise of a chunk batch, `(batch, horizon, dim)`, from libtorch's generator.
    pub fn noise(&self, batch: i64, device: tch::Device) -> Tensor {
        Tensor::randn(
            [batch, self.cfg.horizon, self.cfg.action_dim],
            (Kind::Float, device),
        )
    }

    /// A normalised action chunk per observation by DDIM from the Gaussian `noise`
    /// `(batch, horizon, dim)`. The condition is computed once for all steps.
    pub fn sample(&self, obs: &Batch, noise: &Tensor) -> Tensor {
        self.sample_given_condition(&self.condition(obs), noise)
    }

    /// [`sample`](Self::sample) for a global condition already computed.
    pub fn sample_given_condition(&self, cond: &Tensor, noise: &Tensor) -> Tensor {
        let batch = cond.size()[0];
        let device = cond.device();
        let mut x = noise.to_kind(Kind::Float).to_device(device);
        let steps = self.schedule.ddim_timesteps();
        for (i, &k) in steps.iter().enumerate() {
            let kt = Tensor::full([batch], k as i64, (Kind::Int64, device));
            let kind = self.unet.kind();
            let eps = self
                .unet
                .forward(&x.to_kind(kind), &kt, &cond.to_kind(kind))
                .to_kind(Kind::Float);
            x = self.ddim_update(&x, &eps, k, steps.get(i + 1).copied());
        }
        x
    }

    /// Every DDIM step's FiLM part from the step alone ([`ConditionalUnet1d::step_films`]),
    /// in schedule order: fixed by the weights, computed once after loading them.
    pub fn prepare_steps(&self, device: tch::Device) -> Vec<Vec<Tensor>> {
        tch::no_grad(|| {
            self.schedule
                .ddim_timesteps()
                .iter()
                .map(|&k| self.unet.step_films(k, device))
                .collect()
        })
    }

    /// [`sample_given_condition`](Self::sample_given_condition) with the step parts of the FiLM
    /// projections from [`prepare_steps`](Self::prepare_steps) and the global parts computed
    /// once here, so a denoising step costs the convolutions only. Works in the weights'
    /// kind (f32 or bf16); the DDIM update stays in f32.
    pub fn sample_prepared(
        &self,
        cond: &Tensor,
        step_films: &[Vec<Tensor>],
        noise: &Tensor,
    ) -> Tensor {
        let kind = self.unet.kind();
        let device = cond.device();
        let global = self.unet.global_films(&cond.to_kind(kind));
        let mut x = noise.to_kind(Kind::Float).to_device(device);
        let steps = self.schedule.ddim_timesteps();
        for (i, &k) in steps.iter().enumerate() {
            let films: Vec<Tensor> = match step_films.get(i) {
                Some(s) => global.iter().zip(s).map(|(g, s)| g + s).collect(),
                None => global.iter().map(Tensor::shallow_clone).collect(),
            };
            let eps = self
                .unet
                .forward_films(&x.to_kind(kind), &films)
                .to_kind(Kind::Float);
            x = self.ddim_update(&x, &eps, k, steps.get(i + 1).copied());
        }
        x
    }

    /// The network settings.
    pub fn config(&self) -> &PolicyConfig {
        &self.cfg
    }

    /// [`Schedule::ddim_step`] on tensors.
    fn ddim_update(&self, x: &Tensor, eps: &Tensor, k: usize, prev: Option<usize>) -> Tensor {
        let a = self.schedule.alphas_cumprod[k];
        let a_prev = prev.map_or(1.0, |p| self.schedule.alphas_cumprod[p]);
        let mut x0 = (x - eps * (1.0 - a).sqrt()) / a.sqrt();
        let mut e = eps.shallow_clone();
        if self.cfg.schedule.clip_sample {
            x0 = x0.clamp(-1.0, 1.0);
            e = (x - &x0 * a.sqrt()) / (1.0 - a).sqrt();
        }
        x0 * a_prev.sqrt() + e * (1.0 - a_prev).sqrt()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::resnet::FEATURES;
    use tch::nn::OptimizerConfig;

    /// Two observations told apart by their images (a pattern and its mirror) and state
    /// (all ones, all minus ones), with constant target chunks 0.5 and −0.5 and full masks:
    /// `[chest, hand, state, delta_state, target, mask]`, images `size`².
    pub(crate) fn two_modes(size: i64) -> [Tensor; 6] {
        let dev = tch::Device::Cpu;
        let chest = Tensor::rand([2, 3, size, size], (Kind::Float, dev));
        let hand = chest.flip([3]);
        let state = Tensor::cat(
            &[
                Tensor::ones([1, 11], (Kind::Float, dev)),
                -Tensor::ones([1, 11], (Kind::Float, dev)),
            ],
            0,
        );
        let delta = Tensor::zeros([2, 11], (Kind::Float, dev));
        let target = Tensor::cat(
            &[
                Tensor::full([1, 16, 11], 0.5, (Kind::Float, dev)),
                Tensor::full([1, 16, 11], -0.5, (Kind::Float, dev)),
            ],
            0,
        );
        let mask = Tensor::ones([2, 16], (Kind::Float, dev));
        [chest, hand, state, delta, target, mask]
    }

    fn tiny() -> PolicyConfig {
        PolicyConfig {
            unet: UnetConfig {
                down_dims: vec![32, 64],
                kernel: 3,
                groups: 8,
                step_embed_dim: 32,
            },
            ..Default::default()
        }
    }

    #[test]
    fn ddim_update_matches_the_f64_schedule() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let p = DiffusionPolicy::new(&vs.root(), &tiny());
        let x = Tensor::from_slice(&[0.2f64, -0.5, 3.0]).to_kind(Kind::Double);
        let e = Tensor::from_slice(&[0.1f64, 0.4, -1.0]).to_kind(Kind::Double);
        let got: Vec<f64> = Vec::try_from(p.ddim_update(&x, &e, 50, Some(40))).unwrap();
        let want = p
            .schedule()
            .ddim_step(&[0.2, -0.5, 3.0], &[0.1, 0.4, -1.0], 50, Some(40));
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    /// Training on two observations and their chunks lowers the ε-prediction loss, and
    /// sampling gives finite chunks in the normalised range. (Matching the chunks by DDIM
    /// needs a longer overfit: the trainer's test.)
    #[test]
    fn loss_falls_and_samples_are_bounded() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let policy = DiffusionPolicy::new(&vs.root(), &tiny());
        let mut opt = nn::AdamW::default().build(&vs, 3e-3).unwrap();
        let dev = tch::Device::Cpu;
        // The two observations differ in their images' pattern and in their state.
        let [chest, hand, state, delta, target, mask] = crate::policy::tests::two_modes(16);
        let obs = Batch {
            chest: &chest,
            hand: &hand,
            state: &state,
            delta_state: &delta,
        };
        let mut losses = Vec::new();
        for _ in 0..100 {
            let l = policy.loss(&obs, &target, &mask);
            losses.push(l.double_value(&[]));
            opt.backward_step(&l);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (early, late) = (mean(&losses[..10]), mean(&losses[90..]));
        assert!(late < 0.7 * early, "loss {early} → {late}");
        let sample = tch::no_grad(|| policy.sample(&obs, &policy.noise(2, dev)));
        assert_eq!(sample.size(), vec![2, 16, 11]);
        let max = sample.abs().max().double_value(&[]);
        assert!(max.is_finite() && max <= 1.0 + 1e-6, "{max}");
    }

    /// The prepared sampler (step and global FiLM parts apart) gives the plain sampler's
    /// chunks for the same noise.
    #[test]
    fn prepared_sampling_equals_plain_sampling() {
        tch::manual_seed(5);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let policy = DiffusionPolicy::new(&vs.root(), &tiny());
        let cond = Tensor::randn([3, 2 * FEATURES + 22], (Kind::Float, tch::Device::Cpu));
        let steps = policy.prepare_steps(tch::Device::Cpu);
        let noise = policy.noise(3, tch::Device::Cpu);
        let a = tch::no_grad(|| policy.sample_given_condition(&cond, &noise));
        let b = tch::no_grad(|| policy.sample_prepared(&cond, &steps, &noise));
        let d = (a - b).abs().max().double_value(&[]);
        assert!(d < 1e-4, "{d}");
    }

    /// The denoiser and DDIM overfit two conditions to two chunks: samples land on the chunk
    /// of their condition.
    #[test]
    fn denoiser_overfits_two_modes() {
        const ITERS: usize = 1500;
        tch::manual_seed(3);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let policy = DiffusionPolicy::new(&vs.root(), &tiny());
        let mut opt = nn::AdamW::default().build(&vs, 2e-3).unwrap();
        let dev = tch::Device::Cpu;
        let cond_dim = 2 * FEATURES + 22;
        let one = Tensor::ones([16, cond_dim], (Kind::Float, dev));
        let cond = Tensor::cat(&[&one, &(-&one)], 0);
        let up = Tensor::linspace(-0.6, 0.6, 16, (Kind::Float, dev))
            .view([1, 16, 1])
            .expand([16, 16, 11], false);
        let target = Tensor::cat(&[up.shallow_clone(), -up], 0);
        let mask = Tensor::ones([32, 16], (Kind::Float, dev));
        for _ in 0..ITERS {
            let l = policy.loss_given_condition(&cond, &target, &mask);
            opt.backward_step(&l);
        }
        let sample = tch::no_grad(|| policy.sample_given_condition(&cond, &policy.noise(32, dev)));
        let err = (sample - &target).abs().mean(Kind::Float).double_value(&[]);
        eprintln!("denoiser overfit: mean |sample − target| = {err:.4}");
        assert!(err < 0.1, "mean |sample − target| = {err}");
    }
}
