//! The denoiser (paper §IV-B): a 1D temporal U-Net as Diffusion Policy's ConditionalUnet1D.
//! Conv1d–GroupNorm(8)–Mish blocks; every residual block is FiLM-modulated (per-channel scale
//! and bias) by `[sinusoidal step embedding → MLP ; global condition]`; stride-2 convolutions
//! down, transposed convolutions up, with skips.
//!
//! Shapes: the noisy chunk is `(batch, horizon, action_dim)`, the global condition
//! `(batch, cond_dim)`, the step `(batch,)`; the output has the chunk's shape.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor, nn, nn::Module};

/// U-Net settings. Defaults: Diffusion Policy's (and the paper's) network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnetConfig {
    /// Channels per level, down the U. Default [256, 512, 1024].
    pub down_dims: Vec<i64>,
    /// Convolution kernel. Default 5.
    pub kernel: i64,
    /// Groups of the GroupNorms. Default 8.
    pub groups: i64,
    /// Width of the diffusion-step embedding. Default 256.
    pub step_embed_dim: i64,
}

impl Default for UnetConfig {
    fn default() -> Self {
        Self {
            down_dims: vec![256, 512, 1024],
            kernel: 5,
            groups: 8,
            step_embed_dim: 256,
        }
    }
}

/// Conv1d → GroupNorm → Mish.
#[derive(Debug)]
pub struct Conv1dBlock {
    conv: nn::Conv1D,
    norm: nn::GroupNorm,
}

impl Conv1dBlock {
    /// A block of `c_in` → `c_out` channels.
    pub fn new(p: &nn::Path, c_in: i64, c_out: i64, kernel: i64, groups: i64) -> Self {
        let cfg = nn::ConvConfig {
            padding: kernel / 2,
            ..Default::default()
        };
        Self {
            conv: nn::conv1d(p / "conv", c_in, c_out, kernel, cfg),
            norm: nn::group_norm(p / "norm", groups, c_out, Default::default()),
        }
    }

    /// `(batch, c_in, horizon)` → `(batch, c_out, horizon)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x)).mish()
    }
}

/// Two conv blocks with FiLM in between and a residual connection.
#[derive(Debug)]
pub struct FilmResBlock {
    block1: Conv1dBlock,
    block2: Conv1dBlock,
    film: nn::Linear,
    residual: Option<nn::Conv1D>,
    c_out: i64,
}

impl FilmResBlock {
    /// A block of `c_in` → `c_out` channels conditioned on `cond_dim` numbers.
    pub fn new(p: &nn::Path, cfg: &UnetConfig, cond_dim: i64, c_in: i64, c_out: i64) -> Self {
        Self {
            block1: Conv1dBlock::new(&(p / "block1"), c_in, c_out, cfg.kernel, cfg.groups),
            block2: Conv1dBlock::new(&(p / "block2"), c_out, c_out, cfg.kernel, cfg.groups),
            film: nn::linear(p / "film", cond_dim, 2 * c_out, Default::default()),
            residual: (c_in != c_out)
                .then(|| nn::conv1d(p / "residual", c_in, c_out, 1, Default::default())),
            c_out,
        }
    }

    /// `x`: `(batch, c_in, horizon)`, `cond`: `(batch, cond_dim)`.
    pub fn forward(&self, x: &Tensor, cond: &Tensor) -> Tensor {
        self.forward_film(x, &self.film.forward(&cond.mish()))
    }

    /// The FiLM output's part from the first `split` inputs (no bias), `(batch, 2 c_out)`,
    /// for an input `m` already through Mish.
    fn film_head(&self, m: &Tensor, split: i64) -> Tensor {
        m.matmul(&self.film.ws.narrow(1, 0, split).tr())
    }

    /// The part from the inputs after `split`, with the bias.
    fn film_tail(&self, m: &Tensor, split: i64) -> Tensor {
        let w = self
            .film
            .ws
            .narrow(1, split, self.film.ws.size()[1] - split);
        let out = m.matmul(&w.tr());
        match &self.film.bs {
            Some(b) => out + b,
            None => out,
        }
    }

    /// [`forward`](Self::forward) with the FiLM output `(batch, 2 c_out)` given.
    pub fn forward_film(&self, x: &Tensor, film: &Tensor) -> Tensor {
        let h = self.block1.forward(x);
        let film = film.unsqueeze(-1); // (batch, 2 c_out, 1)
        let scale = film.narrow(1, 0, self.c_out);
        let bias = film.narrow(1, self.c_out, self.c_out);
        let h = self.block2.forward(&(&h * scale + bias));
        let skip = match &self.residual {
            Some(conv) => conv.forward(x),
            None => x.shallow_clone(),
        };
        h + skip
    }
}

/// The sinusoidal embedding of diffusion steps, `(batch,)` → `(batch, dim)`.
pub fn sinusoidal_embedding(steps: &Tensor, dim: i64) -> Tensor {
    let half = dim / 2;
    let scale = (10_000f64).ln() / (half - 1).max(1) as f64;
    let freqs = (Tensor::arange(half, (Kind::Float, steps.device())) * -scale).exp();
    let args = steps.to_kind(Kind::Float).unsqueeze(-1) * freqs.unsqueeze(0);
    Tensor::cat(&[args.sin(), args.cos()], -1)
}

struct Level {
    res1: FilmResBlock,
    res2: FilmResBlock,
    resample: Option<Resample>,
}

enum Resample {
    Down(nn::Conv1D),
    Up(nn::ConvTranspose1D),
}

impl Resample {
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Resample::Down(c) => c.forward(x),
            Resample::Up(c) => c.forward(x),
        }
    }
}

/// The conditional 1D U-Net: predicts the noise of a noisy action chunk.
pub struct ConditionalUnet1d {
    step_mlp1: nn::Linear,
    step_mlp2: nn::Linear,
    down: Vec<Level>,
    mid1: FilmResBlock,
    mid2: FilmResBlock,
    up: Vec<Level>,
    final_block: Conv1dBlock,
    final_conv: nn::Conv1D,
    step_embed_dim: i64,
}

impl ConditionalUnet1d {
    /// A U-Net over chunks of `action_dim` numbers per step, conditioned on `global_cond_dim`.
    pub fn new(p: &nn::Path, cfg: &UnetConfig, action_dim: i64, global_cond_dim: i64) -> Self {
        let e = cfg.step_embed_dim;
        let cond_dim = e + global_cond_dim;
        let mut dims = vec![action_dim];
        dims.extend(cfg.down_dims.iter().copied());
        let pairs: Vec<(i64, i64)> = dims.windows(2).map(|w| (w[0], w[1])).collect();
        let n = pairs.len();
        let down = pairs
            .iter()
            .enumerate()
            .map(|(i, &(c_in, c_out))| {
                let q = p / "down" / i;
                Level {
                    res1: FilmResBlock::new(&(&q / "res1"), cfg, cond_dim, c_in, c_out),
                    res2: FilmResBlock::new(&(&q / "res2"), cfg, cond_dim, c_out, c_out),
                    resample: (i + 1 < n).then(|| {
                        Resample::Down(nn::conv1d(
                            &q / "downsample",
                            c_out,
                            c_out,
                            3,
                            nn::ConvConfig {
                                stride: 2,
                                padding: 1,
                                ..Default::default()
                            },
                        ))
                    }),
                }
            })
            .collect();
        let mid = *cfg.down_dims.last().unwrap_or(&action_dim);
        let up = pairs[1..]
            .iter()
            .rev()
            .enumerate()
            .map(|(i, &(c_in, c_out))| {
                let q = p / "up" / i;
                Level {
                    res1: FilmResBlock::new(&(&q / "res1"), cfg, cond_dim, c_out * 2, c_in),
                    res2: FilmResBlock::new(&(&q / "res2"), cfg, cond_dim, c_in, c_in),
                    // Every up level undoes one of the n − 1 downsamplings.
                    resample: Some(Resample::Up(nn::conv_transpose1d(
                        &q / "upsample",
                        c_in,
                        c_in,
                        4,
                        nn::ConvTransposeConfig {
                            stride: 2,
                            padding: 1,
                            ..Default::default()
                        },
                    ))),
                }
            })
            .collect();
        let start = cfg.down_dims.first().copied().unwrap_or(action_dim);
        Self {
            step_mlp1: nn::linear(p / "step_mlp1", e, 4 * e, Default::default()),
            step_mlp2: nn::linear(p / "step_mlp2", 4 * e, e, Default::default()),
            down,
            mid1: FilmResBlock::new(&(p / "mid1"), cfg, cond_dim, mid, mid),
            mid2: FilmResBlock::new(&(p / "mid2"), cfg, cond_dim, mid, mid),
            up,
            final_block: Conv1dBlock::new(
                &(p / "final_block"),
                start,
                start,
                cfg.kernel,
                cfg.groups,
            ),
            final_conv: nn::conv1d(p / "final_conv", start, action_dim, 1, Default::default()),
            step_embed_dim: e,
        }
    }

    /// The global part of every FiLM input, `[step embedding ; global condition]`.
    fn condition(&self, steps: &Tensor, global_cond: &Tensor) -> Tensor {
        let emb = sinusoidal_embedding(steps, self.step_embed_dim).to_kind(self.kind());
        let emb = self.step_mlp2.forward(&self.step_mlp1.forward(&emb).mish());
        Tensor::cat(&[emb, global_cond.shallow_clone()], -1)
    }

    /// Predicted noise for `noisy` `(batch, horizon, action_dim)` at `steps` `(batch,)` given
    /// `global_cond` `(batch, cond)`.
    pub fn forward(&self, noisy: &Tensor, steps: &Tensor, global_cond: &Tensor) -> Tensor {
        let cond = self.condition(steps, global_cond).mish();
        let films: Vec<Tensor> = self
            .blocks()
            .iter()
            .map(|b| b.film.forward(&cond))
            .collect();
        self.forward_films(noisy, &films)
    }

    /// The FiLM residual blocks in the order [`forward_films`](Self::forward_films) uses them.
    fn blocks(&self) -> Vec<&FilmResBlock> {
        let mut out = Vec::new();
        for level in &self.down {
            out.extend([&level.res1, &level.res2]);
        }
        out.extend([&self.mid1, &self.mid2]);
        for level in &self.up {
            out.extend([&level.res1, &level.res2]);
        }
        out
    }

    /// Every block's FiLM part from the diffusion step `k` alone (the step embedding through
    /// its MLP), `(1, 2 c)` each: fixed once the weights are, so inference computes it once
    /// per step of its schedule at load time.
    pub fn step_films(&self, k: usize, device: tch::Device) -> Vec<Tensor> {
        let kt = Tensor::from_slice(&[k as i64]).to_device(device);
        let emb = sinusoidal_embedding(&kt, self.step_embed_dim).to_kind(self.kind());
        let emb = self
            .step_mlp2
            .forward(&self.step_mlp1.forward(&emb).mish())
            .mish();
        self.blocks()
            .iter()
            .map(|b| b.film_head(&emb, self.step_embed_dim))
            .collect()
    }

    /// Every block's FiLM part from the global condition (with the bias), `(batch, 2 c)`:
    /// the same in all denoising steps of one prediction.
    pub fn global_films(&self, global_cond: &Tensor) -> Vec<Tensor> {
        let m = global_cond.mish();
        self.blocks()
            .iter()
            .map(|b| b.film_tail(&m, self.step_embed_dim))
            .collect()
    }

    /// The floating-point kind of the weights.
    pub fn kind(&self) -> Kind {
        self.final_conv.ws.kind()
    }

    /// The denoiser with every block's FiLM output given (`films[b]`: `(batch, 2 c_b)`, in
    /// block order): the step and the global condition enter only through them.
    pub fn forward_films(&self, noisy: &Tensor, films: &[Tensor]) -> Tensor {
        let mut film = films.iter();
        let mut next = |x: &Tensor, b: &FilmResBlock| match film.next() {
            Some(f) => b.forward_film(x, f),
            None => x.shallow_clone(),
        };
        let mut x = noisy.transpose(1, 2); // (batch, action_dim, horizon)
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = next(&x, &level.res1);
            x = next(&x, &level.res2);
            skips.push(x.shallow_clone());
            if let Some(r) = &level.resample {
                x = r.forward(&x);
            }
        }
        x = next(&x, &self.mid1);
        x = next(&x, &self.mid2);
        for level in &self.up {
            let skip = skips.pop().unwrap_or_else(|| x.shallow_clone());
            x = Tensor::cat(&[x, skip], 1);
            x = next(&x, &level.res1);
            x = next(&x, &level.res2);
            if let Some(r) = &level.resample {
                x = r.forward(&x);
            }
        }
        self.final_conv
            .forward(&self.final_block.forward(&x))
            .transpose(1, 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_round_trip_through_the_u() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = UnetConfig {
            down_dims: vec![32, 64, 128],
            kernel: 5,
            groups: 8,
            step_embed_dim: 32,
        };
        let net = ConditionalUnet1d::new(&vs.root(), &cfg, 11, 20);
        let x = Tensor::randn([3, 16, 11], (Kind::Float, tch::Device::Cpu));
        let k = Tensor::from_slice(&[0i64, 50, 99]);
        let c = Tensor::randn([3, 20], (Kind::Float, tch::Device::Cpu));
        let y = net.forward(&x, &k, &c);
        assert_eq!(y.size(), vec![3, 16, 11]);
        // Different steps condition the output differently.
        let y2 = net.forward(&x, &Tensor::from_slice(&[1i64, 50, 99]), &c);
        let d0 = (y.get(0) - y2.get(0)).abs().max().double_value(&[]);
        let d1 = (y.get(1) - y2.get(1)).abs().max().double_value(&[]);
        assert!(d0 > 0.0 && d1 == 0.0, "{d0} {d1}");
    }

    #[test]
    fn split_films_equal_the_full_forward() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(2);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = UnetConfig {
            down_dims: vec![16, 32],
            kernel: 3,
            groups: 8,
            step_embed_dim: 16,
        };
        let net = ConditionalUnet1d::new(&vs.root(), &cfg, 11, 10);
        let x = Tensor::randn([2, 16, 11], (Kind::Float, tch::Device::Cpu));
        let c = Tensor::randn([2, 10], (Kind::Float, tch::Device::Cpu));
        let full = net.forward(&x, &Tensor::from_slice(&[37i64, 37]), &c);
        let films: Vec<Tensor> = net
            .step_films(37, tch::Device::Cpu)
            .iter()
            .zip(net.global_films(&c))
            .map(|(s, g)| g + s)
            .collect();
        let split = net.forward_films(&x, &films);
        let d = (full - split).abs().max().double_value(&[]);
        assert!(d < 1e-5, "{d}");
    }

    #[test]
    fn default_network_has_the_papers_size() {
        let _rng = crate::torch_rng_lock();
        let vs = nn::VarStore::new(tch::Device::Cpu);
        // Condition: two 512-d ResNet-18 features + s_t (11) + Δs_{t-1} (11).
        let _net = ConditionalUnet1d::new(&vs.root(), &UnetConfig::default(), 11, 2 * 512 + 22);
        let params: i64 = vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum();
        eprintln!("default U-Net: {params} parameters");
        // Diffusion Policy's ConditionalUnet1D at these sizes has about 65-80 M parameters.
        assert!(
            (60_000_000..90_000_000).contains(&params),
            "{params} parameters"
        );
    }

    #[test]
    fn sinusoidal_embedding_known_values() {
        let _rng = crate::torch_rng_lock();
        let e = sinusoidal_embedding(&Tensor::from_slice(&[0i64, 1]), 4);
        let v: Vec<f32> = Vec::try_from(e.flatten(0, -1)).unwrap();
        // half = 2, freqs = [1, 1e-4]: step 0 → [0, 0, 1, 1]; step 1 → [sin 1, sin 1e-4, cos 1, cos 1e-4].
        assert_eq!(&v[..4], &[0.0, 0.0, 1.0, 1.0]);
        assert!((v[4] - 1f32.sin()).abs() < 1e-6 && (v[5] - 1e-4).abs() < 1e-7);
    }
}
