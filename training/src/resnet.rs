//! The vision encoder (paper §IV-B): ResNet-18 without its classifier, global average pooled
//! to 512 features, every BatchNorm replaced by a GroupNorm of `channels / 16` groups as
//! Diffusion Policy does. One encoder is shared by the chest and hand images.
//!
//! Input `(batch, 3, height, width)` in `[0, 1]`, normalised inside with the ImageNet mean and
//! standard deviation; output `(batch, 512)`.
//!
//! Global average pooling makes the features (nearly) invariant to where things are in the
//! image; [`Pooling::SpatialSoftmax`] (Diffusion Policy's and robomimic's choice for
//! manipulation from images) keeps the expected image position of `K` learned keypoints
//! instead, `(batch, 2K)`. Small images can drop the stem's max-pool so the last feature map
//! keeps twice the resolution.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor, nn, nn::Module};

/// Features out of the encoder.
pub const FEATURES: i64 = 512;

fn conv(p: nn::Path, c_in: i64, c_out: i64, k: i64, stride: i64, padding: i64) -> nn::Conv2D {
    nn::conv2d(
        p,
        c_in,
        c_out,
        k,
        nn::ConvConfig {
            stride,
            padding,
            bias: false,
            ..Default::default()
        },
    )
}

fn norm(p: nn::Path, c: i64) -> nn::GroupNorm {
    nn::group_norm(p, (c / 16).max(1), c, Default::default())
}

/// The basic residual block of ResNet-18.
#[derive(Debug)]
pub struct BasicBlock {
    conv1: nn::Conv2D,
    norm1: nn::GroupNorm,
    conv2: nn::Conv2D,
    norm2: nn::GroupNorm,
    downsample: Option<(nn::Conv2D, nn::GroupNorm)>,
}

impl BasicBlock {
    /// A block of `c_in` → `c_out` channels with the first convolution's `stride`.
    pub fn new(p: &nn::Path, c_in: i64, c_out: i64, stride: i64) -> Self {
        Self {
            conv1: conv(p / "conv1", c_in, c_out, 3, stride, 1),
            norm1: norm(p / "norm1", c_out),
            conv2: conv(p / "conv2", c_out, c_out, 3, 1, 1),
            norm2: norm(p / "norm2", c_out),
            downsample: (stride != 1 || c_in != c_out).then(|| {
                (
                    conv(p / "downsample" / "conv", c_in, c_out, 1, stride, 0),
                    norm(p / "downsample" / "norm", c_out),
                )
            }),
        }
    }

    /// `(batch, c_in, h, w)` → `(batch, c_out, h / stride, w / stride)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.norm1.forward(&self.conv1.forward(x)).relu();
        let h = self.norm2.forward(&self.conv2.forward(&h));
        let skip = match &self.downsample {
            Some((c, n)) => n.forward(&c.forward(x)),
            None => x.shallow_clone(),
        };
        (h + skip).relu()
    }
}

/// How the last feature map becomes a vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Pooling {
    /// Global average pooling (the paper's): `8 · width` features.
    #[default]
    Avg,
    /// A 1×1 convolution to `keypoints` maps, each a softmax over the positions whose
    /// expected (x, y) in `[-1, 1]` are the features: `2 · keypoints` of them.
    SpatialSoftmax {
        /// Keypoints.
        keypoints: i64,
    },
    /// Both: the keypoints' `2 · keypoints` coordinates say where things are, the map's
    /// global average (`8 · width`) says what the view looks like — a room whose light went
    /// off, which keypoints alone barely register (a softmax's expected position does not
    /// move when every feature dims).
    SpatialSoftmaxAndAvg {
        /// Keypoints.
        keypoints: i64,
    },
}

/// The encoder's shape. Defaults: ResNet-18 (64 wide, max-pooled stem, average pooled).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EncoderShape {
    /// Channels after the stem.
    pub width: i64,
    /// Whether the stem max-pools (ResNet-18 does: the map shrinks 32×, else 16×).
    pub stem_maxpool: bool,
    /// The pooling.
    pub pooling: Pooling,
}

impl Default for EncoderShape {
    fn default() -> Self {
        Self {
            width: 64,
            stem_maxpool: true,
            pooling: Pooling::Avg,
        }
    }
}

/// ResNet-18 with GroupNorm, pooled.
#[derive(Debug)]
pub struct ResNet18Gn {
    conv1: nn::Conv2D,
    norm1: nn::GroupNorm,
    layers: Vec<BasicBlock>,
    keypoints: Option<nn::Conv2D>,
    shape: EncoderShape,
    features: i64,
}

impl ResNet18Gn {
    /// The encoder under `p` (torchvision's widths: 64 channels after the stem).
    pub fn new(p: &nn::Path) -> Self {
        Self::with_width(p, 64)
    }

    /// ResNet-18's structure with `width` channels after the stem (64 in ResNet-18), doubling
    /// at every stage, pooled to `8 · width` features. Narrow widths are for CPU-sized
    /// presets; GroupNorms keep 16 channels per group (at least one group).
    pub fn with_width(p: &nn::Path, width: i64) -> Self {
        Self::with_shape(
            p,
            EncoderShape {
                width,
                ..EncoderShape::default()
            },
        )
    }

    /// The encoder of `shape` (weights under `p`; the keypoint convolution, when pooled by
    /// spatial softmax, is `keypoints`).
    pub fn with_shape(p: &nn::Path, shape: EncoderShape) -> Self {
        let width = shape.width;
        let mut layers = Vec::with_capacity(8);
        let mut c_in = width;
        for (i, (c_out, stride)) in [(width, 1), (2 * width, 2), (4 * width, 2), (8 * width, 2)]
            .into_iter()
            .enumerate()
        {
            let q = p / format!("layer{}", i + 1);
            layers.push(BasicBlock::new(&(&q / "0"), c_in, c_out, stride));
            layers.push(BasicBlock::new(&(&q / "1"), c_out, c_out, 1));
            c_in = c_out;
        }
        let keypoint_conv =
            |k: i64| nn::conv2d(p / "keypoints", 8 * width, k, 1, Default::default());
        let (keypoints, features) = match shape.pooling {
            Pooling::Avg => (None, 8 * width),
            Pooling::SpatialSoftmax { keypoints } => {
                (Some(keypoint_conv(keypoints)), 2 * keypoints)
            }
            Pooling::SpatialSoftmaxAndAvg { keypoints } => {
                (Some(keypoint_conv(keypoints)), 2 * keypoints + 8 * width)
            }
        };
        Self {
            conv1: conv(p / "conv1", 3, width, 7, 2, 3),
            norm1: norm(p / "norm1", width),
            layers,
            keypoints,
            shape,
            features,
        }
    }

    /// Features out: 512 for ResNet-18's width and pooling.
    pub fn features(&self) -> i64 {
        self.features
    }

    /// How much smaller the last feature map is than the image: 32, or 16 without the
    /// stem's max-pool.
    pub fn downsampling(&self) -> i64 {
        if self.shape.stem_maxpool { 32 } else { 16 }
    }

    /// `(batch, 3, h, w)` in `[0, 1]` → `(batch, features)`.
    pub fn forward(&self, images: &Tensor) -> Tensor {
        let map = self.forward_spatial(images);
        let avg = |m: &Tensor| m.adaptive_avg_pool2d([1, 1]).flatten(1, -1);
        match (&self.keypoints, self.shape.pooling) {
            (Some(k), Pooling::SpatialSoftmaxAndAvg { .. }) => {
                Tensor::cat(&[spatial_softmax(&k.forward(&map)), avg(&map)], 1)
            }
            (Some(k), _) => spatial_softmax(&k.forward(&map)),
            (None, _) => avg(&map),
        }
    }

    /// The last feature map before pooling, `(batch, 8 · width, ⌈h/32⌉, ⌈w/32⌉)` (16 without
    /// the stem's max-pool).
    pub fn forward_spatial(&self, images: &Tensor) -> Tensor {
        let device = images.device();
        let mean = Tensor::from_slice(&[0.485f32, 0.456, 0.406])
            .view([1, 3, 1, 1])
            .to_device(device);
        let std = Tensor::from_slice(&[0.229f32, 0.224, 0.225])
            .view([1, 3, 1, 1])
            .to_device(device);
        // Normalised in f32, then in the weights' kind (f32, or bf16 at inference).
        let x = ((images.to_kind(Kind::Float) - mean) / std).to_kind(self.conv1.ws.kind());
        let mut x = self.norm1.forward(&self.conv1.forward(&x)).relu();
        if self.shape.stem_maxpool {
            x = stem_max_pool(&x);
        }
        for block in &self.layers {
            x = block.forward(&x);
        }
        x
    }
}

/// ResNet's stem max-pool (3×3, stride 2, padding 1), `(batch, c, h, w)` →
/// `(batch, c, ⌈h/2⌉, ⌈w/2⌉)`, computed on a channels-last copy and returned contiguous.
///
/// libtorch's NCHW max-pool is scalar: on the 2 × 64 × 112² stem map of a 224² pair it takes
/// ~6.5 ms, its channels-last kernel (vectorised over channels) ~0.5 ms, and the two layout
/// copies ~0.3 ms. A maximum is exact, so the result is bit-identical.
fn stem_max_pool(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1])
        .contiguous()
        .permute([0, 3, 1, 2])
        .max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false)
        .contiguous()
}

/// `(batch, K, h, w)` maps → `(batch, 2K)`: each map's softmax over its positions, and the
/// expected (x, y) of it, both in `[-1, 1]` (x along the width).
pub fn spatial_softmax(maps: &Tensor) -> Tensor {
    let (batch, k, h, w) = maps.size4().unwrap_or((0, 0, 1, 1));
    let kind = maps.kind();
    let device = maps.device();
    let p = maps
        .to_kind(Kind::Float)
        .view([batch, k, h * w])
        .softmax(-1, Kind::Float);
    let coords = |n: i64| {
        if n > 1 {
            Tensor::linspace(-1.0, 1.0, n, (Kind::Float, device))
        } else {
            Tensor::zeros([1], (Kind::Float, device))
        }
    };
    let xs = coords(w)
        .view([1, w])
        .expand([h, w], false)
        .reshape([h * w]);
    let ys = coords(h)
        .view([h, 1])
        .expand([h, w], false)
        .reshape([h * w]);
    let ex = (&p * xs.view([1, 1, h * w])).sum_dim_intlist(-1, false, Kind::Float);
    let ey = (&p * ys.view([1, 1, h * w])).sum_dim_intlist(-1, false, Kind::Float);
    Tensor::stack(&[ex, ey], -1)
        .view([batch, 2 * k])
        .to_kind(kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `sim` preset's encoder shape (width 16, no stem max-pool) pooled by `pooling`.
    fn narrow_unpooled_stem(vs: &nn::VarStore, pooling: Pooling) -> ResNet18Gn {
        let shape = EncoderShape {
            width: 16,
            stem_maxpool: false,
            pooling,
        };
        ResNet18Gn::with_shape(&vs.root(), shape)
    }

    #[test]
    fn spatial_softmax_finds_where_a_map_peaks_and_keeps_the_map_s_resolution() {
        let _rng = crate::torch_rng_lock();
        // One map peaking at the top-right corner, one at the bottom-left: (1, -1), (-1, 1).
        let mut m = vec![0f32; 2 * 4 * 4];
        m[3] = 50.0; // map 0, row 0, col 3
        m[16 + 12] = 50.0; // map 1, row 3, col 0
        let maps = Tensor::from_slice(&m).view([1, 2, 4, 4]);
        let out = spatial_softmax(&maps);
        let v: Vec<f32> = out.view([-1]).try_into().unwrap();
        for (got, want) in v.iter().zip([1.0, -1.0, -1.0, 1.0]) {
            assert!((got - want).abs() < 1e-3, "{v:?}");
        }
        // Without the stem's max-pool and with keypoints: a 64² image keeps a 4×4 map.
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let net = narrow_unpooled_stem(&vs, Pooling::SpatialSoftmax { keypoints: 32 });
        let x = Tensor::rand([2, 3, 64, 64], (Kind::Float, tch::Device::Cpu));
        assert_eq!(net.forward_spatial(&x).size(), vec![2, 128, 4, 4]);
        assert_eq!(net.forward(&x).size(), vec![2, 64]);
        assert_eq!((net.features(), net.downsampling()), (64, 16));
    }

    #[test]
    fn keypoints_and_average_concatenate_where_and_what() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let net = narrow_unpooled_stem(&vs, Pooling::SpatialSoftmaxAndAvg { keypoints: 32 });
        let x = Tensor::rand([2, 3, 64, 64], (Kind::Float, tch::Device::Cpu));
        let y = net.forward(&x);
        assert_eq!(y.size(), vec![2, 64 + 128]);
        assert_eq!(net.features(), 192);
        // The tail is the map's global average, the head its keypoints.
        let map = net.forward_spatial(&x);
        let avg = map.adaptive_avg_pool2d([1, 1]).flatten(1, -1);
        let d = (y.narrow(1, 64, 128) - avg).abs().max().double_value(&[]);
        assert!(d < 1e-6, "{d}");
        let keypoints = y.narrow(1, 0, 64);
        assert!(keypoints.abs().max().double_value(&[]) <= 1.0 + 1e-6);
    }

    #[test]
    fn pools_to_512_features_with_resnet18_size() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let net = ResNet18Gn::new(&vs.root());
        let x = Tensor::rand([2, 3, 64, 80], (Kind::Float, tch::Device::Cpu));
        let y = net.forward(&x);
        assert_eq!(y.size(), vec![2, FEATURES]);
        let params: i64 = vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum();
        // torchvision's resnet18 without fc: 11 176 512 parameters (GroupNorm has BatchNorm's
        // affine parameter count).
        assert_eq!(params, 11_176_512);
        // Different images, different features.
        let d = (y.get(0) - y.get(1)).abs().max().double_value(&[]);
        assert!(d > 0.0);
    }

    #[test]
    fn channels_last_stem_pool_equals_the_nchw_pool() {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(0);
        // Odd and even sizes, f32 and bf16: a maximum is exact in either layout.
        for (h, w) in [(112, 112), (33, 20)] {
            for kind in [Kind::Float, Kind::BFloat16] {
                let x = Tensor::randn([2, 8, h, w], (Kind::Float, tch::Device::Cpu)).to_kind(kind);
                let want = x.max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
                let got = stem_max_pool(&x);
                assert_eq!(got.size(), want.size());
                assert!(got.is_contiguous());
                assert!(got.equal(&want), "{h}x{w} {kind:?}");
            }
        }
    }
}
