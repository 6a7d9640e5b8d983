//! A batch as the networks take it: borrowed observation tensors ([`Batch`]), a batch
//! gathered from a [`Dataset`] onto a device (images cropped), and the seed streams that make
//! batch order, crops and sampling reproducible.

use tch::{Device, Tensor};

use crate::dataset::{Dataset, crop};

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

/// Tensors of one batch on `device`: images cropped (randomly with `offsets`, else centred).
pub(crate) struct BatchTensors {
    pub chest: Tensor,
    pub hand: Tensor,
    pub state: Tensor,
    pub delta_state: Tensor,
    pub chunks: Tensor,
    pub mask: Tensor,
}

impl BatchTensors {
    pub(crate) fn gather(
        data: &Dataset,
        rows: &[usize],
        crop_px: i64,
        offsets: Option<&[(i64, i64)]>,
        device: Device,
    ) -> Self {
        let idx = Tensor::from_slice(&rows.iter().map(|&r| r as i64).collect::<Vec<_>>());
        let pick = |t: &Tensor| t.index_select(0, &idx);
        Self {
            chest: crop(&pick(&data.chest), crop_px, offsets).to_device(device),
            hand: crop(&pick(&data.hand), crop_px, offsets).to_device(device),
            state: pick(&data.state).to_device(device),
            delta_state: pick(&data.delta_state).to_device(device),
            chunks: pick(&data.chunks).to_device(device),
            mask: pick(&data.mask).to_device(device),
        }
    }

    pub(crate) fn obs(&self) -> Batch<'_> {
        Batch {
            chest: &self.chest,
            hand: &self.hand,
            state: &self.state,
            delta_state: &self.delta_state,
        }
    }
}

/// A 64-bit seed of `(seed, stream, index)` (SplitMix64 mixing).
pub(crate) fn seed_of(seed: u64, stream: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(index.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
pub(crate) mod tests {
    use tch::{Kind, Tensor};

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
}
