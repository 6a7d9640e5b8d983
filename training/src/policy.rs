//! The cross-view diffusion policy (paper §IV-B): one ResNet-18-GN shared by the chest and
//! hand images; their pooled features concatenated with the normalised state `s_t` and the
//! one-step history `Δs_{t-1}` form the global condition of the FiLM U-Net, which predicts the
//! noise of a normalised action chunk. Training minimises `‖ε − ε_θ(a^k, k, o_t)‖²` over the
//! valid steps of a chunk; inference runs DDIM from Gaussian noise.
//!
//! Shapes: images `(batch, 3, h, w)` in `[0, 1]`; state and history `(batch, 11)`; chunks
//! `(batch, horizon, 11)`; masks `(batch, horizon)`.

use tch::{Kind, Tensor, nn};

use crate::batch::Batch;
use crate::config::PolicyConfig;
use crate::resnet::ResNet18Gn;
use crate::schedule::Schedule;
use crate::unet::{ConditionalUnet1d, LOW_PRECISION_MIN_WEIGHTS, Weights};

/// A packed denoiser ([`DiffusionPolicy::pack_denoiser`]) samples the DDIM steps whose
/// noise-to-clean-sample gain ([`Schedule::eps_to_x0_gain`]) exceeds this on the trained
/// weights instead: there the packed weights' rounding is amplified most, and deterministic
/// DDIM carries it to the end. Of the default 10 steps that is the first (gain 7.1; the
/// second's is 3.3): on the paper's network with int8 weights, the chunk's largest deviation
/// from f32 is 0.07 with that one step on f32 weights, 0.06 with two, 0.12–0.17 with none
/// (BENCHMARKS.md, "Policy inference").
pub const PACKED_MAX_EPS_GAIN: f64 = 4.0;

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
                .forward_with(
                    &x.to_kind(kind),
                    &kt,
                    &cond.to_kind(kind),
                    self.weights_at(k),
                )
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
                .forward_films_with(&x.to_kind(kind), &films, self.weights_at(k))
                .to_kind(Kind::Float);
            x = self.ddim_update(&x, &eps, k, steps.get(i + 1).copied());
        }
        x
    }

    /// Runs the denoiser's convolutions as GEMMs from now on, on weights in `kind` for the
    /// layers of at least [`LOW_PRECISION_MIN_WEIGHTS`] and f32 for the rest
    /// ([`ConditionalUnet1d::pack`]): inference only, on loaded weights.
    pub fn pack_denoiser(&mut self, kind: Kind) {
        self.unet.pack(kind, LOW_PRECISION_MIN_WEIGHTS);
    }

    /// The weights DDIM step `k` denoises with: the trained f32 ones (through the packed
    /// GEMMs where packed) where the step's gain exceeds [`PACKED_MAX_EPS_GAIN`], the packed
    /// low-precision ones after.
    fn weights_at(&self, k: usize) -> Weights {
        if self.schedule.eps_to_x0_gain(k) > PACKED_MAX_EPS_GAIN {
            Weights::Full
        } else {
            Weights::Packed
        }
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
mod tests {
    use super::*;
    use crate::resnet::FEATURES;
    use crate::unet::UnetConfig;
    use tch::nn::OptimizerConfig;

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
        let _rng = crate::torch_rng_lock();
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
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(1);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let policy = DiffusionPolicy::new(&vs.root(), &tiny());
        let mut opt = nn::AdamW::default().build(&vs, 3e-3).unwrap();
        let dev = tch::Device::Cpu;
        // The two observations differ in their images' pattern and in their state.
        let [chest, hand, state, delta, target, mask] = crate::batch::tests::two_modes(16);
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
        let _rng = crate::torch_rng_lock();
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
        let _rng = crate::torch_rng_lock();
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
        let err = (&sample - &target)
            .abs()
            .mean(Kind::Float)
            .double_value(&[]);
        // Every sample lies nearer its own condition's chunk than the other mode's (a sample
        // that ignored its condition would sit between them, 0.3 from both on average).
        let own = (&sample - &target)
            .abs()
            .mean_dim(&[1i64, 2][..], false, Kind::Float);
        let other = (&sample + &target)
            .abs()
            .mean_dim(&[1i64, 2][..], false, Kind::Float);
        let wrong = own.gt_tensor(&other).sum(Kind::Int64).int64_value(&[]);
        eprintln!(
            "denoiser overfit: mean |sample − target| = {err:.4}, {wrong} of 32 nearer the other mode"
        );
        // Measured 0.071 alone; 0.066–0.10 when other tests drew from libtorch's global
        // generator in between (before `torch_rng_lock`): the bound leaves room for a seed.
        assert!(
            wrong == 0 && err < 0.15,
            "mean |sample − target| = {err}, {wrong} wrong"
        );
    }
}
