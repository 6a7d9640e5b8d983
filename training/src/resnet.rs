//! The vision encoder (paper §IV-B): ResNet-18 without its classifier, global average pooled
//! to 512 features, every BatchNorm replaced by a GroupNorm of `channels / 16` groups as
//! Diffusion Policy does. One encoder is shared by the chest and hand images.
//!
//! Input `(batch, 3, height, width)` in `[0, 1]`, normalised inside with the ImageNet mean and
//! standard deviation; output `(batch, 512)`.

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

/// ResNet-18 with GroupNorm, pooled.
#[derive(Debug)]
pub struct ResNet18Gn {
    conv1: nn::Conv2D,
    norm1: nn::GroupNorm,
    layers: Vec<BasicBlock>,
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
        Self {
            conv1: conv(p / "conv1", 3, width, 7, 2, 3),
            norm1: norm(p / "norm1", width),
            layers,
            features: 8 * width,
        }
    }

    /// Features out: 512 for ResNet-18's width.
    pub fn features(&self) -> i64 {
        self.features
    }

    /// `(batch, 3, h, w)` in `[0, 1]` → `(batch, 512)`.
    pub fn forward(&self, images: &Tensor) -> Tensor {
        self.forward_spatial(images)
            .adaptive_avg_pool2d([1, 1])
            .flatten(1, -1)
    }

    /// The last feature map before pooling, `(batch, 8 · width, ⌈h/32⌉, ⌈w/32⌉)`.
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
        let mut x = self
            .norm1
            .forward(&self.conv1.forward(&x))
            .relu()
            .max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
        for block in &self.layers {
            x = block.forward(&x);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_to_512_features_with_resnet18_size() {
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
}
