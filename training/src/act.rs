//! The ACT baseline (Zhao et al. 2023; paper §V-A): a conditional VAE whose decoder is a
//! transformer encoder-decoder. The encoder side reads `[z ; s_t ; Δs_{t-1} ; image tokens]`
//! (the shared ResNet-18's last feature map of both cameras, projected, with learned position
//! embeddings); `T_p` learned queries decode the action chunk in one pass. In training a
//! transformer encoder over `[CLS ; s_t ; a_{t:t+T_p}]` gives the posterior of the 32-d style
//! latent `z`; the loss is the masked L1 of the chunk plus `kl_weight` × KL to `N(0, I)`.
//! At inference `z = 0`.
//!
//! Shapes as [`crate::DiffusionPolicy`]: images `(batch, 3, h, w)`, state and history
//! `(batch, 11)`, chunks `(batch, horizon, 11)`, masks `(batch, horizon)`.

use tch::{Kind, Tensor, nn, nn::Module};

use crate::batch::Batch;
use crate::config::{ActConfig, PolicyConfig};
use crate::resnet::{EncoderShape, Pooling, ResNet18Gn};

/// Multi-head attention.
#[derive(Debug)]
struct Attention {
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    out: nn::Linear,
    heads: i64,
}

impl Attention {
    fn new(p: &nn::Path, d: i64, heads: i64) -> Self {
        let l = |n: &str| nn::linear(p / n, d, d, Default::default());
        Self {
            q: l("q"),
            k: l("k"),
            v: l("v"),
            out: l("out"),
            heads,
        }
    }

    /// `x` attends to `mem`: `(batch, n, d)`, `(batch, m, d)` → `(batch, n, d)`.
    fn forward(&self, x: &Tensor, mem: &Tensor) -> Tensor {
        let (b, n, d) = x.size3().unwrap_or((0, 0, 0));
        let m = mem.size()[1];
        let h = self.heads;
        let split = |t: Tensor, len: i64| t.view([b, len, h, d / h]).transpose(1, 2);
        let q = split(self.q.forward(x), n);
        let k = split(self.k.forward(mem), m);
        let v = split(self.v.forward(mem), m);
        let a = Tensor::scaled_dot_product_attention(
            &q,
            &k,
            &v,
            None::<Tensor>,
            0.0,
            false,
            None,
            false,
        );
        self.out
            .forward(&a.transpose(1, 2).contiguous().view([b, n, d]))
    }
}

/// A post-norm transformer layer (DETR's): self-attention, optional cross-attention, MLP.
#[derive(Debug)]
struct Layer {
    attn: Attention,
    norm1: nn::LayerNorm,
    cross: Option<(Attention, nn::LayerNorm)>,
    ff1: nn::Linear,
    ff2: nn::Linear,
    norm2: nn::LayerNorm,
}

impl Layer {
    fn new(p: &nn::Path, cfg: &ActConfig, cross: bool) -> Self {
        let d = cfg.d_model;
        let ln = |n: &str| nn::layer_norm(p / n, vec![d], Default::default());
        Self {
            attn: Attention::new(&(p / "attn"), d, cfg.heads),
            norm1: ln("norm1"),
            cross: cross.then(|| {
                (
                    Attention::new(&(p / "cross"), d, cfg.heads),
                    ln("norm_cross"),
                )
            }),
            ff1: nn::linear(p / "ff1", d, cfg.ff_dim, Default::default()),
            ff2: nn::linear(p / "ff2", cfg.ff_dim, d, Default::default()),
            norm2: ln("norm2"),
        }
    }

    fn forward(&self, x: &Tensor, mem: Option<&Tensor>) -> Tensor {
        let mut x = self.norm1.forward(&(x + self.attn.forward(x, x)));
        if let (Some((attn, norm)), Some(m)) = (&self.cross, mem) {
            x = norm.forward(&(&x + attn.forward(&x, m)));
        }
        let ff = self.ff2.forward(&self.ff1.forward(&x).relu());
        self.norm2.forward(&(x + ff))
    }
}

/// The ACT policy.
#[derive(Debug)]
pub struct Act {
    encoder: ResNet18Gn,
    image_proj: nn::Conv2D,
    image_pos: Tensor,
    state_proj: nn::Linear,
    delta_proj: nn::Linear,
    latent_proj: nn::Linear,
    extra_pos: Tensor,
    enc: Vec<Layer>,
    dec: Vec<Layer>,
    queries: Tensor,
    head: nn::Linear,
    // The CVAE posterior.
    cls: Tensor,
    post_state: nn::Linear,
    post_action: nn::Linear,
    post_pos: Tensor,
    post: Vec<Layer>,
    post_out: nn::Linear,
    /// What it was built from: ACT's settings, the chunk shape, the inputs.
    policy: PolicyConfig,
}

impl Act {
    /// The network under `p` for `crop`² images: `policy`'s ACT settings, chunk shape,
    /// encoder shape and inputs.
    pub fn new(p: &nn::Path, policy: &PolicyConfig, crop: i64) -> Self {
        let cfg = &policy.act;
        let (horizon, action_dim) = (policy.horizon, policy.action_dim);
        let encoder = policy.encoder_shape();
        let d = cfg.d_model;
        // ACT reads the feature map as tokens: it is never pooled.
        let encoder = ResNet18Gn::with_shape(
            &(p / "encoder"),
            EncoderShape {
                pooling: Pooling::Avg,
                ..encoder
            },
        );
        let down = encoder.downsampling();
        let side = (crop + down - 1) / down;
        let tokens = 2 * side * side;
        let init = nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        let lin = |n: &str, i: i64| nn::linear(p / n, i, d, Default::default());
        Self {
            image_proj: nn::conv2d(
                p / "image_proj",
                encoder.features(),
                d,
                1,
                Default::default(),
            ),
            image_pos: p.var("image_pos", &[1, tokens, d], init),
            state_proj: lin("state_proj", action_dim),
            delta_proj: lin("delta_proj", action_dim),
            latent_proj: lin("latent_proj", cfg.latent_dim),
            extra_pos: p.var("extra_pos", &[1, 3, d], init),
            enc: (0..cfg.encoder_layers)
                .map(|i| Layer::new(&(p / "enc" / i), cfg, false))
                .collect(),
            dec: (0..cfg.decoder_layers)
                .map(|i| Layer::new(&(p / "dec" / i), cfg, true))
                .collect(),
            queries: p.var("queries", &[1, horizon, d], init),
            head: nn::linear(p / "head", d, action_dim, Default::default()),
            cls: p.var("cls", &[1, 1, d], init),
            post_state: lin("post_state", action_dim),
            post_action: lin("post_action", action_dim),
            post_pos: p.var("post_pos", &[1, 2 + horizon, d], init),
            post: (0..cfg.encoder_layers)
                .map(|i| Layer::new(&(p / "post" / i), cfg, false))
                .collect(),
            post_out: nn::linear(p / "post_out", d, 2 * cfg.latent_dim, Default::default()),
            encoder,
            policy: policy.clone(),
        }
    }

    /// The memory the decoder reads: `[z ; s ; Δs ; image tokens]` encoded.
    fn memory(&self, obs: &Batch, z: &Tensor) -> Tensor {
        let batch = obs.chest.size()[0];
        let maps = self
            .encoder
            .forward_spatial(&Tensor::cat(&[obs.chest, obs.hand], 0))
            .to_kind(Kind::Float);
        let tokens = self.image_proj.forward(&maps); // (2b, d, h, w)
        let (_, d, h, w) = tokens.size4().unwrap_or((0, 0, 0, 0));
        let tokens = tokens.view([2 * batch, d, h * w]).transpose(1, 2); // (2b, hw, d)
        let chest = tokens.narrow(0, 0, batch);
        let hand = tokens.narrow(0, batch, batch);
        let images = Tensor::cat(&[chest, hand], 1);
        let n = images.size()[1].min(self.image_pos.size()[1]);
        let images = images.narrow(1, 0, n) + self.image_pos.narrow(1, 0, n);
        let extra = Tensor::stack(
            &[
                self.latent_proj.forward(z),
                self.state_proj.forward(&self.policy.state_input(obs.state)),
                self.delta_proj
                    .forward(&self.policy.delta_state_input(obs.delta_state)),
            ],
            1,
        ) + &self.extra_pos;
        let mut x = Tensor::cat(&[extra, images], 1);
        for layer in &self.enc {
            x = layer.forward(&x, None);
        }
        x
    }

    /// The chunk for observations and a latent `z` `(batch, latent)`.
    fn decode(&self, obs: &Batch, z: &Tensor) -> Tensor {
        let mem = self.memory(obs, z);
        let batch = mem.size()[0];
        let mut x = self
            .queries
            .expand([batch, self.policy.horizon, self.policy.act.d_model], false);
        for layer in &self.dec {
            x = layer.forward(&x, Some(&mem));
        }
        self.head.forward(&x)
    }

    /// The training loss of chunks `(batch, horizon, dim)` with masks: masked L1 plus the
    /// weighted KL of the posterior. Uses libtorch's generator for the latent's noise.
    pub fn loss(&self, obs: &Batch, chunks: &Tensor, mask: &Tensor) -> Tensor {
        let batch = chunks.size()[0];
        let s = self
            .post_state
            .forward(&self.policy.state_input(obs.state))
            .unsqueeze(1);
        let a = self.post_action.forward(chunks);
        let x = Tensor::cat(
            &[
                self.cls.expand([batch, 1, self.policy.act.d_model], false),
                s,
                a,
            ],
            1,
        ) + &self.post_pos;
        let mut x = x;
        for layer in &self.post {
            x = layer.forward(&x, None);
        }
        let stats = self.post_out.forward(&x.select(1, 0));
        let mu = stats.narrow(1, 0, self.policy.act.latent_dim);
        let logvar = stats.narrow(1, self.policy.act.latent_dim, self.policy.act.latent_dim);
        let z = &mu + (&logvar * 0.5).exp() * mu.randn_like();
        let pred = self.decode(obs, &z);
        let m = mask.to_kind(Kind::Float).unsqueeze(-1);
        let l1 = ((pred - chunks).abs() * &m).sum(Kind::Float)
            / (m.sum(Kind::Float) * self.policy.action_dim as f64).clamp_min(1.0);
        let kl = ((mu.square() + logvar.exp() - &logvar - 1.0) * 0.5)
            .sum_dim_intlist(1, false, Kind::Float)
            .mean(Kind::Float);
        l1 + kl * self.policy.act.kl_weight
    }

    /// A zero chunk batch (ACT needs no noise; for interfaces shared with diffusion).
    pub fn zeros(&self, batch: i64, device: tch::Device) -> Tensor {
        Tensor::zeros(
            [batch, self.policy.horizon, self.policy.action_dim],
            (Kind::Float, device),
        )
    }

    /// The chunk at the prior's mean (`z = 0`), `(batch, horizon, dim)`, clipped to the
    /// normalised range.
    pub fn predict(&self, obs: &Batch) -> Tensor {
        let batch = obs.chest.size()[0];
        let z = Tensor::zeros(
            [batch, self.policy.act.latent_dim],
            (Kind::Float, obs.chest.device()),
        );
        self.decode(obs, &z).clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;

    fn small() -> ActConfig {
        ActConfig {
            d_model: 32,
            heads: 4,
            encoder_layers: 1,
            decoder_layers: 1,
            ff_dim: 64,
            latent_dim: 8,
            kl_weight: 10.0,
        }
    }

    #[test]
    fn shapes_and_an_overfit_of_two_chunks() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(4);
        let dev = tch::Device::Cpu;
        let vs = nn::VarStore::new(dev);
        let policy = PolicyConfig {
            encoder_width: 8,
            act: small(),
            ..PolicyConfig::default()
        };
        let act = Act::new(&vs.root(), &policy, 32);
        let [chest, hand, state, delta, target, mask] = crate::batch::tests::two_modes(32);
        let obs = Batch {
            chest: &chest,
            hand: &hand,
            state: &state,
            delta_state: &delta,
        };
        assert_eq!(act.predict(&obs).size(), vec![2, 16, 11]);
        let mut opt = nn::AdamW::default().build(&vs, 1e-3).unwrap();
        for _ in 0..200 {
            opt.backward_step(&act.loss(&obs, &target, &mask));
        }
        let err = (tch::no_grad(|| act.predict(&obs)) - &target)
            .abs()
            .mean(Kind::Float)
            .double_value(&[]);
        assert!(err < 0.1, "mean |chunk − target| = {err}");
    }
}
