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

/// Which weights a packed layer computes with in one call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weights {
    /// The trained weights, through libtorch's own layer (f32 as trained).
    Trained,
    /// The trained f32 weights through the packed GEMM where the layer was
    /// [`pack`](Conv1d::pack)ed (the same numbers as [`Trained`](Self::Trained) to f32
    /// rounding, with the packed path's fewer calls); the trained layer elsewhere.
    Full,
    /// The packed low-precision weights where the layer has them, its f32 GEMM where it was
    /// packed without (a small layer), the trained layer elsewhere.
    Packed,
}

/// The fewest weights a layer must have for [`Conv1d::pack`] to give it a low-precision copy.
///
/// Below this a bf16 GEMM costs more than the f32 one at the denoiser's batch-1 sizes: its
/// oneDNN call has a fixed ~20 µs, MKL's f32 GEMM ~4–6 µs, and the f32 weights of a layer this
/// small (512 KiB) sit in the cache. Measured with PyTorch 2.13 on an AMD EPYC (Zen 5, 2
/// threads), f32 against bf16 and its conversions: 320 × 64 weights 8.5 / 21 µs, 640 × 128
/// 16–22 / 24–31 µs, 640 × 256 30.5 / 31.1 µs, 1280 × 256 60 / 30 µs (BENCHMARKS.md).
pub const LOW_PRECISION_MIN_WEIGHTS: i64 = 1 << 17;

/// A 1D convolution: libtorch's, as trained, or — once [`pack`](Self::pack)ed for
/// inference — one GEMM on weights reshaped once (and, for a large layer, converted once).
///
/// At batch 1 and horizons of 16, 8 and 4 the denoiser's convolutions are bound by the bytes
/// of weights they read (the paper's U-Net reads 78 M of them per DDIM step), not by
/// arithmetic: as a GEMM the input is unfolded to `(horizon, c_in · kernel)` rows and
/// multiplied by the `(c_out, c_in · kernel)` weight matrix, in bf16 (half the bytes of f32,
/// on AMX / AVX512-BF16 where the CPU has them) or int8 where the layer is large enough for
/// that to pay ([`LOW_PRECISION_MIN_WEIGHTS`]); the result is biased and returned in f32.
#[derive(Debug)]
pub struct Conv1d {
    conv: nn::Conv1D,
    kernel: i64,
    stride: i64,
    padding: i64,
    packed: Option<Packed>,
}

/// A layer's weights as one GEMM operand, `(rows, inner)`: in f32 (a view of the trained
/// weights where their layout allows) and, for a large layer, a low-precision copy; and its
/// f32 bias.
#[derive(Debug)]
struct Packed {
    full: Tensor,
    low: Option<LowPrecision>,
    bias: Option<Tensor>,
}

/// A layer's GEMM weights in bf16, or in int8 quantised symmetrically per row (output
/// channel) with each row's step in `scales` (bf16); either takes bf16 activations.
#[derive(Debug)]
struct LowPrecision {
    weight: Tensor,
    scales: Option<Tensor>,
}

impl LowPrecision {
    /// `w` `(rows, inner)` in bf16, or int8 where libtorch's int8 kernel takes its shape.
    fn new(w: &Tensor, kind: Kind) -> Self {
        // libtorch's int8 kernel takes inner sizes in whole 32s (it faults on others): such a
        // layer stays bf16.
        let inner = w.size().get(1).copied().unwrap_or(0);
        if kind != Kind::Int8 || inner % 32 != 0 {
            return Self {
                weight: w.to_kind(Kind::BFloat16).contiguous(),
                scales: None,
            };
        }
        let w = w.to_kind(Kind::Float);
        let scales = (w.abs().amax([1], true) / 127.0).clamp_min(1e-12);
        let q = (&w / &scales)
            .round()
            .clamp(-127.0, 127.0)
            .to_kind(Kind::Int8);
        Self {
            weight: q.contiguous(),
            scales: Some(scales.view([-1]).to_kind(Kind::BFloat16)),
        }
    }

    /// `x` `(batch, n, inner)` times the weight's rows: `(batch, n, rows)` in f32.
    fn apply(&self, x: &Tensor) -> Tensor {
        let x = x.to_kind(Kind::BFloat16);
        let y = match &self.scales {
            Some(scales) => {
                let (batch, n, inner) = x.size3().unwrap_or((1, 1, 1));
                // libtorch's int8 kernel wants its rows contiguous (a 1×1 layer's input is a
                // transposed view).
                x.reshape([batch * n, inner])
                    .contiguous()
                    .internal_weight_int8pack_mm(&self.weight, scales)
                    .view([batch, n, -1])
            }
            None => x.linear::<Tensor>(&self.weight, None),
        };
        y.to_kind(Kind::Float)
    }
}

impl Packed {
    /// `w` `(rows, inner)` f32; a low-precision copy in `kind` (bf16 or int8) when it has
    /// at least `min_weights` weights and `kind` is not f32.
    fn new(w: &Tensor, bias: Option<&Tensor>, kind: Kind, min_weights: i64) -> Self {
        let low = (kind != Kind::Float && w.numel() as i64 >= min_weights)
            .then(|| LowPrecision::new(w, kind));
        Self {
            full: w.to_kind(Kind::Float),
            low,
            bias: bias.map(|b| b.to_kind(Kind::Float)),
        }
    }

    /// `x` `(batch, n, inner)` f32 times the weight's rows, biased: `(batch, n, rows)` f32,
    /// on the low-precision weights where `weights` asks for them and the layer has them.
    fn apply(&self, x: &Tensor, weights: Weights) -> Tensor {
        match self.low.as_ref().filter(|_| weights == Weights::Packed) {
            Some(low) => {
                let y = low.apply(x);
                match &self.bias {
                    Some(b) => y + b,
                    None => y,
                }
            }
            None => x.linear(&self.full, self.bias.as_ref()),
        }
    }

    /// `x` times the weight's rows without the bias (a transposed convolution adds it after
    /// the overlap).
    fn apply_unbiased(&self, x: &Tensor, weights: Weights) -> Tensor {
        match self.low.as_ref().filter(|_| weights == Weights::Packed) {
            Some(low) => low.apply(x),
            None => x.linear::<Tensor>(&self.full, None),
        }
    }
}

impl Conv1d {
    /// A convolution of `c_in` → `c_out` channels under `p` (weights `p/weight`, `p/bias`).
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, kernel: i64, stride: i64, padding: i64) -> Self {
        let cfg = nn::ConvConfig {
            stride,
            padding,
            ..Default::default()
        };
        Self {
            conv: nn::conv1d(p, c_in, c_out, kernel, cfg),
            kernel,
            stride,
            padding,
            packed: None,
        }
    }

    /// Runs this convolution as a GEMM from now on, on a copy of its weights in `kind` if it
    /// has at least `min_weights` of them and on its f32 weights otherwise (inference only:
    /// the packed weights do not follow training).
    pub fn pack(&mut self, kind: Kind, min_weights: i64) {
        let ws = &self.conv.ws; // (c_out, c_in, kernel)
        let c_out = ws.size()[0];
        self.packed = Some(Packed::new(
            &ws.reshape([c_out, -1]),
            self.conv.bs.as_ref(),
            kind,
            min_weights,
        ));
    }

    /// `(batch, c_in, horizon)` → `(batch, c_out, horizon / stride)` with the given weights.
    pub fn forward_with(&self, x: &Tensor, weights: Weights) -> Tensor {
        let Some(p) = self.packed.as_ref().filter(|_| weights != Weights::Trained) else {
            return self.conv.forward(x);
        };
        let (batch, c_in) = (x.size()[0], x.size()[1]);
        // (batch, horizon', c_in · kernel): channel-major, tap-minor, as the weight's rows.
        let cols = if self.kernel == 1 && self.stride == 1 {
            x.transpose(1, 2)
        } else {
            x.constant_pad_nd([self.padding, self.padding])
                .unfold(2, self.kernel, self.stride)
                .permute([0, 2, 1, 3])
                .reshape([batch, -1, c_in * self.kernel])
        };
        p.apply(&cols, weights).transpose(1, 2)
    }

    /// The floating-point kind of the trained weights.
    pub fn kind(&self) -> Kind {
        self.conv.ws.kind()
    }
}

/// A 1D transposed convolution (the U-Net's ×2 upsampling): libtorch's, or packed for
/// inference as one GEMM to every output tap, `(horizon, c_out · kernel)`, overlap-added to
/// `stride · horizon` positions.
#[derive(Debug)]
pub struct ConvTranspose1d {
    conv: nn::ConvTranspose1D,
    kernel: i64,
    stride: i64,
    padding: i64,
    packed: Option<Packed>,
}

impl ConvTranspose1d {
    /// A transposed convolution of `c_in` → `c_out` channels under `p`.
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, kernel: i64, stride: i64, padding: i64) -> Self {
        let cfg = nn::ConvTransposeConfig {
            stride,
            padding,
            ..Default::default()
        };
        Self {
            conv: nn::conv_transpose1d(p, c_in, c_out, kernel, cfg),
            kernel,
            stride,
            padding,
            packed: None,
        }
    }

    /// Runs this layer as a GEMM from now on, as [`Conv1d::pack`] (inference only).
    pub fn pack(&mut self, kind: Kind, min_weights: i64) {
        let ws = &self.conv.ws; // (c_in, c_out, kernel)
        let c_in = ws.size()[0];
        self.packed = Some(Packed::new(
            &ws.reshape([c_in, -1]).tr(),
            self.conv.bs.as_ref(),
            kind,
            min_weights,
        ));
    }

    /// `(batch, c_in, horizon)` → `(batch, c_out, stride · (horizon − 1) + kernel − 2 ·
    /// padding)` with the given weights.
    pub fn forward_with(&self, x: &Tensor, weights: Weights) -> Tensor {
        let Some(p) = self.packed.as_ref().filter(|_| weights != Weights::Trained) else {
            return self.conv.forward(x);
        };
        let (batch, _c_in, len) = x.size3().unwrap_or((1, 1, 1));
        let (k, s) = (self.kernel, self.stride);
        let c_out = p.full.size()[0] / k;
        // Every input position's contribution to its `kernel` output taps.
        let taps = p
            .apply_unbiased(&x.transpose(1, 2), weights)
            .view([batch, len, c_out, k]);
        let full_len = s * (len - 1) + k;
        let out = Tensor::zeros([batch, c_out, full_len], (Kind::Float, x.device()));
        for j in 0..k {
            let mut at = out.slice(2, j, j + s * (len - 1) + 1, s);
            let _ = at.g_add_(&taps.select(3, j).transpose(1, 2));
        }
        let out = out.narrow(2, self.padding, full_len - 2 * self.padding);
        match &p.bias {
            Some(b) => out + b.view([1, c_out, 1]),
            None => out,
        }
    }
}

/// Conv1d → GroupNorm → Mish.
#[derive(Debug)]
pub struct Conv1dBlock {
    conv: Conv1d,
    norm: nn::GroupNorm,
}

impl Conv1dBlock {
    /// A block of `c_in` → `c_out` channels.
    pub fn new(p: &nn::Path, c_in: i64, c_out: i64, kernel: i64, groups: i64) -> Self {
        Self {
            conv: Conv1d::new(p / "conv", c_in, c_out, kernel, 1, kernel / 2),
            norm: nn::group_norm(p / "norm", groups, c_out, Default::default()),
        }
    }

    /// `(batch, c_in, horizon)` → `(batch, c_out, horizon)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.forward_with(x, Weights::Packed)
    }

    /// [`forward`](Self::forward) with the given weights.
    pub fn forward_with(&self, x: &Tensor, weights: Weights) -> Tensor {
        self.norm
            .forward(&self.conv.forward_with(x, weights))
            .mish()
    }
}

/// Two conv blocks with FiLM in between and a residual connection.
#[derive(Debug)]
pub struct FilmResBlock {
    block1: Conv1dBlock,
    block2: Conv1dBlock,
    film: nn::Linear,
    residual: Option<Conv1d>,
    c_out: i64,
}

impl FilmResBlock {
    /// A block of `c_in` → `c_out` channels conditioned on `cond_dim` numbers.
    pub fn new(p: &nn::Path, cfg: &UnetConfig, cond_dim: i64, c_in: i64, c_out: i64) -> Self {
        Self {
            block1: Conv1dBlock::new(&(p / "block1"), c_in, c_out, cfg.kernel, cfg.groups),
            block2: Conv1dBlock::new(&(p / "block2"), c_out, c_out, cfg.kernel, cfg.groups),
            film: nn::linear(p / "film", cond_dim, 2 * c_out, Default::default()),
            residual: (c_in != c_out).then(|| Conv1d::new(p / "residual", c_in, c_out, 1, 1, 0)),
            c_out,
        }
    }

    /// Packs its convolutions ([`Conv1d::pack`]).
    fn pack(&mut self, kind: Kind, min_weights: i64) {
        self.block1.conv.pack(kind, min_weights);
        self.block2.conv.pack(kind, min_weights);
        if let Some(r) = &mut self.residual {
            r.pack(kind, min_weights);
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
        self.forward_film_with(x, film, Weights::Packed)
    }

    /// [`forward_film`](Self::forward_film) with the given weights.
    pub fn forward_film_with(&self, x: &Tensor, film: &Tensor, weights: Weights) -> Tensor {
        let h = self.block1.forward_with(x, weights);
        let film = film.unsqueeze(-1); // (batch, 2 c_out, 1)
        let scale = film.narrow(1, 0, self.c_out);
        let bias = film.narrow(1, self.c_out, self.c_out);
        let h = self.block2.forward_with(&(&h * scale + bias), weights);
        let skip = match &self.residual {
            Some(conv) => conv.forward_with(x, weights),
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
    Down(Conv1d),
    Up(ConvTranspose1d),
}

impl Resample {
    fn forward(&self, x: &Tensor, weights: Weights) -> Tensor {
        match self {
            Resample::Down(c) => c.forward_with(x, weights),
            Resample::Up(c) => c.forward_with(x, weights),
        }
    }

    fn pack(&mut self, kind: Kind, min_weights: i64) {
        match self {
            Resample::Down(c) => c.pack(kind, min_weights),
            Resample::Up(c) => c.pack(kind, min_weights),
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
    final_conv: Conv1d,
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
                        Resample::Down(Conv1d::new(&q / "downsample", c_out, c_out, 3, 2, 1))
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
                    resample: Some(Resample::Up(ConvTranspose1d::new(
                        &q / "upsample",
                        c_in,
                        c_in,
                        4,
                        2,
                        1,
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
            final_conv: Conv1d::new(p / "final_conv", start, action_dim, 1, 1, 0),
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
        self.forward_with(noisy, steps, global_cond, Weights::Packed)
    }

    /// [`forward`](Self::forward) with the given weights.
    pub fn forward_with(
        &self,
        noisy: &Tensor,
        steps: &Tensor,
        global_cond: &Tensor,
        weights: Weights,
    ) -> Tensor {
        let cond = self.condition(steps, global_cond).mish();
        let films: Vec<Tensor> = self
            .blocks()
            .iter()
            .map(|b| b.film.forward(&cond))
            .collect();
        self.forward_films_with(noisy, &films, weights)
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
        self.final_conv.kind()
    }

    /// Runs every convolution of the U as a GEMM from now on ([`Conv1d::pack`]), on weights
    /// in `kind` for the layers with at least `min_weights` ([`LOW_PRECISION_MIN_WEIGHTS`]
    /// for inference) and in f32 for the rest; the norms, activations, FiLM and skips stay in
    /// the weights' own kind. Inference only: call it on loaded, frozen weights.
    pub fn pack(&mut self, kind: Kind, min_weights: i64) {
        let levels = self.down.iter_mut().chain(self.up.iter_mut());
        for level in levels {
            for block in [&mut level.res1, &mut level.res2] {
                block.pack(kind, min_weights);
            }
            if let Some(r) = &mut level.resample {
                r.pack(kind, min_weights);
            }
        }
        self.mid1.pack(kind, min_weights);
        self.mid2.pack(kind, min_weights);
        self.final_block.conv.pack(kind, min_weights);
        self.final_conv.pack(kind, min_weights);
    }

    /// The denoiser with every block's FiLM output given (`films[b]`: `(batch, 2 c_b)`, in
    /// block order): the step and the global condition enter only through them.
    pub fn forward_films(&self, noisy: &Tensor, films: &[Tensor]) -> Tensor {
        self.forward_films_with(noisy, films, Weights::Packed)
    }

    /// [`forward_films`](Self::forward_films) with the given weights (a sampler takes the
    /// trained ones for the steps that amplify the denoiser's error most).
    pub fn forward_films_with(&self, noisy: &Tensor, films: &[Tensor], weights: Weights) -> Tensor {
        let mut film = films.iter();
        let mut next = |x: &Tensor, b: &FilmResBlock| match film.next() {
            Some(f) => b.forward_film_with(x, f, weights),
            None => x.shallow_clone(),
        };
        let mut x = noisy.transpose(1, 2); // (batch, action_dim, horizon)
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = next(&x, &level.res1);
            x = next(&x, &level.res2);
            skips.push(x.shallow_clone());
            if let Some(r) = &level.resample {
                x = r.forward(&x, weights);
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
                x = r.forward(&x, weights);
            }
        }
        self.final_conv
            .forward_with(&self.final_block.forward_with(&x, weights), weights)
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

    /// Packed into GEMMs the U computes what libtorch's convolutions compute: to rounding on
    /// f32 weights (every layer kind: kernel 5 and 1, the stride-2 downsampling, the
    /// transposed upsampling), within bf16's precision on bf16 weights, and within int8's
    /// (per-channel steps, bf16 activations) on int8 weights.
    #[test]
    fn packed_convolutions_compute_the_same_u() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(4);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = UnetConfig {
            down_dims: vec![16, 32, 64],
            kernel: 5,
            groups: 8,
            step_embed_dim: 16,
        };
        let mut net = ConditionalUnet1d::new(&vs.root(), &cfg, 11, 10);
        let x = Tensor::randn([2, 16, 11], (Kind::Float, tch::Device::Cpu));
        let k = Tensor::from_slice(&[3i64, 70]);
        let c = Tensor::randn([2, 10], (Kind::Float, tch::Device::Cpu));
        let want = tch::no_grad(|| net.forward(&x, &k, &c));
        let scale = want.abs().max().double_value(&[]);
        let deviation = |net: &ConditionalUnet1d, weights: Weights| {
            let got = tch::no_grad(|| net.forward_with(&x, &k, &c, weights));
            (got - &want).abs().max().double_value(&[]) / scale
        };
        for (kind, tol) in [
            (Kind::Float, 1e-5),
            (Kind::BFloat16, 2e-2),
            (Kind::Int8, 4e-2),
        ] {
            // Every layer in `kind` (these are small), then only the large ones: none here.
            tch::no_grad(|| net.pack(kind, 0));
            let d = deviation(&net, Weights::Packed);
            assert!(d < tol, "{kind:?}: max |Δ| {d} of the output's range");
            assert!(
                kind == Kind::Float || d > 0.0,
                "{kind:?}: the packed copy went unused"
            );
            // The f32 view of the same packed layers is the trained network to rounding.
            let d = deviation(&net, Weights::Full);
            assert!(d < 1e-5, "{kind:?} packed, f32 weights: max |Δ| {d}");
            tch::no_grad(|| net.pack(kind, LOW_PRECISION_MIN_WEIGHTS));
            let d = deviation(&net, Weights::Packed);
            assert!(d < 1e-5, "{kind:?} above the size floor: max |Δ| {d}");
        }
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
