//! Training settings (paper §V-A) as one TOML, with the paper's defaults and named presets,
//! and the schedules they imply: linear warm-up then cosine learning rate, and Diffusion
//! Policy's EMA warm-up. The network's settings (`PolicyConfig`, with the ACT baseline's
//! `ActConfig`) live here too, beneath both networks, so that neither network module needs
//! the other.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::resnet::{EncoderShape, Pooling};
use crate::schedule::ScheduleConfig;
use crate::unet::UnetConfig;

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
    /// Whether the base part of `Δs_{t-1}` (its first three entries: the base's last
    /// increment, m and rad in the base frame) is an input, when `delta_state_input` is.
    /// Measured on the book (BENCHMARKS.md): masking it alone does not lengthen the short
    /// turn to table B, since the hand's increment tells the turn's phase too; it keeps the
    /// grasps that the whole mask costs. Default true (the paper's observation).
    #[serde(default = "yes")]
    pub delta_state_base_input: bool,
    /// The model: `diffusion` (the paper's) or `act` (the baseline). Default diffusion.
    pub model: ModelKind,
    /// ACT's settings (with `model = "act"`).
    pub act: ActConfig,
}

fn yes() -> bool {
    true
}

/// `v` (a state or state increment, f32, base first) with its base part — the first three
/// entries of the last axis: x, y in m and heading in rad — zeroed.
fn without_base(v: Tensor) -> Tensor {
    let dim = v.size().last().copied().unwrap_or(0);
    let keep = Tensor::ones([dim], (Kind::Float, v.device()));
    let _ = keep.narrow(0, 0, 3.min(dim)).fill_(0.0);
    v * keep
}

impl PolicyConfig {
    /// `s_t` as the network takes it: the normalised state with the base pose zeroed when it
    /// is not an input.
    pub fn state_input(&self, state: &Tensor) -> Tensor {
        let state = state.to_kind(Kind::Float);
        if self.state_base_input {
            state
        } else {
            without_base(state)
        }
    }

    /// `Δs_{t-1}` as the network takes it: zeroed when it is not an input, its base part
    /// zeroed when that is not.
    pub fn delta_state_input(&self, delta_state: &Tensor) -> Tensor {
        let d = delta_state.to_kind(Kind::Float);
        if !self.delta_state_input {
            return d.zeros_like();
        }
        if self.delta_state_base_input {
            d
        } else {
            without_base(d)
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
            delta_state_base_input: true,
            model: ModelKind::Diffusion,
            act: ActConfig::default(),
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

/// ACT settings. Defaults: the paper's baseline (4 encoder and 4 decoder layers, chunk 16,
/// KL weight 10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActConfig {
    /// Transformer width. Default 256.
    pub d_model: i64,
    /// Attention heads. Default 8.
    pub heads: i64,
    /// Encoder layers (the CVAE posterior encoder has as many). Default 4.
    pub encoder_layers: i64,
    /// Decoder layers. Default 4.
    pub decoder_layers: i64,
    /// Feed-forward width. Default 1024.
    pub ff_dim: i64,
    /// Style latent size. Default 32.
    pub latent_dim: i64,
    /// Weight of the KL term. Default 10.
    pub kl_weight: f64,
}

impl Default for ActConfig {
    fn default() -> Self {
        Self {
            d_model: 256,
            heads: 8,
            encoder_layers: 4,
            decoder_layers: 4,
            ff_dim: 1024,
            latent_dim: 32,
            kl_weight: 10.0,
        }
    }
}

/// EMA of the weights (Diffusion Policy's `EMAModel`): `decay = 1 − (1 + step / inv_gamma)^−power`,
/// clamped to `[min_decay, max_decay]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmaConfig {
    /// Warm-up power. Default 0.75.
    pub power: f64,
    /// Warm-up time scale, steps. Default 1.
    pub inv_gamma: f64,
    /// Smallest decay. Default 0.
    pub min_decay: f64,
    /// Largest decay. Default 0.9999 (the paper's).
    pub max_decay: f64,
}

impl Default for EmaConfig {
    fn default() -> Self {
        Self {
            power: 0.75,
            inv_gamma: 1.0,
            min_decay: 0.0,
            max_decay: 0.9999,
        }
    }
}

impl EmaConfig {
    /// The decay at optimiser step `step` (0 for the first update).
    pub fn decay(&self, step: u64) -> f64 {
        if step == 0 {
            return 0.0;
        }
        let d = 1.0 - (1.0 + step as f64 / self.inv_gamma).powf(-self.power);
        d.clamp(self.min_decay, self.max_decay)
    }
}

/// Everything a training run is made of. Defaults: the paper's (§V-A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of weights, noise, sampling order and the split. Default 0.
    pub seed: u64,
    /// Samples per step. Default 64.
    pub batch_size: usize,
    /// Passes over the training split. Default 20.
    pub epochs: usize,
    /// Instead of `epochs`: at least this many optimiser steps, in whole epochs — a compute
    /// budget that does not grow with the data (CPU presets). Default none.
    #[serde(default)]
    pub steps: Option<u64>,
    /// Peak learning rate (AdamW). Default 1e-4.
    pub lr: f64,
    /// AdamW betas. Default (0.95, 0.999).
    pub betas: [f64; 2],
    /// AdamW weight decay. Default 1e-6.
    pub weight_decay: f64,
    /// Linear warm-up steps, then cosine decay to zero. Default 500.
    pub warmup_steps: u64,
    /// EMA of the weights, used for evaluation and saved.
    pub ema: EmaConfig,
    /// Images are resized to this square, px, before cropping. Default 240.
    pub image_resize: i64,
    /// Crop size: random for training, centred for evaluation, px. Default 224.
    pub image_crop: i64,
    /// Share of sessions held out for validation (at least one when there are two; 0 holds
    /// none out). Default 0.1.
    pub val_fraction: f64,
    /// Share of training samples whose `Δs_{t-1}` is dropped (zeroed as the input mask
    /// zeroes it), drawn per sample from the step's seed stream; validation and deployment
    /// always see it. ChauffeurNet's "past motion dropout" (Bansal et al. 2018) against the
    /// copycat problem: a network that cannot always read the last step's motion has to read
    /// the phase of the task from the images too. In 0..=1. Default 0 (the paper's).
    pub delta_state_dropout: f64,
    /// Share of training samples whose whole low-dimensional state is dropped: `s_t` and
    /// `Δs_{t-1}` zeroed together (a sample it drops loses `Δs_{t-1}` whatever
    /// `delta_state_dropout` drew), per sample from its own stream of the step's seed;
    /// validation and deployment always see both. Proprioception dropout: in scripted or
    /// practised demonstrations the hand moves in step with the base, so the hand's pose
    /// alone tells how far a turn has gone, and a network that always has it stops its turn
    /// where its own hand says, not where the room is. Measured on the book (0.5, BENCHMARKS):
    /// it grasps more often than past-motion dropout alone but places less often (16 % of
    /// 50 against 38 % and 20 % for two training seeds of that recipe, so within the
    /// recipe's spread), its hand short of the mat; the turn is no better. In 0..=1.
    /// Default 0 (the paper's).
    pub state_dropout: f64,
    /// The network.
    pub policy: PolicyConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            batch_size: 64,
            epochs: 20,
            steps: None,
            lr: 1e-4,
            betas: [0.95, 0.999],
            weight_decay: 1e-6,
            warmup_steps: 500,
            ema: EmaConfig::default(),
            image_resize: 240,
            image_crop: 224,
            val_fraction: 0.1,
            delta_state_dropout: 0.0,
            state_dropout: 0.0,
            policy: PolicyConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The same images, encoder and schedule with the ACT baseline's decoder in place of the
    /// U-Net: a 2-layer, 128-wide, 4-head transformer (the act-tiny and act-sim presets).
    fn with_small_act(self) -> Self {
        TrainConfig {
            policy: PolicyConfig {
                model: ModelKind::Act,
                act: ActConfig {
                    d_model: 128,
                    heads: 4,
                    encoder_layers: 2,
                    decoder_layers: 2,
                    ff_dim: 256,
                    ..ActConfig::default()
                },
                ..self.policy
            },
            ..self
        }
    }
}

/// A named preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Preset {
    /// The paper's network and schedule.
    #[cfg_attr(feature = "clap", value(alias = "default"))]
    Paper,
    /// A smaller U-Net of the same structure, for CPU inference within ~100 ms.
    Fast,
    /// Trains in minutes on 2 CPU cores: 64² images, ResNet-18's structure at a quarter of its
    /// width, a two-level U-Net.
    Tiny,
    /// The ACT baseline with the paper's images and optimiser (§V-A: 4-layer encoder-decoder,
    /// chunk 16, KL weight 10).
    Act,
    /// ACT at the tiny preset's images and encoder, a 2-layer 128-wide transformer.
    ActTiny,
    /// ACT with the sim preset's images, encoder and schedule and the act-tiny transformer:
    /// the baseline a study compares with the sim preset's diffusion policy (the same
    /// observations and training schedule, §V-B).
    ActSim,
    /// Learns a simulator task on 2 CPU cores in under 30 minutes (BENCHMARKS.md has the
    /// sweep that chose it): 5000 optimiser steps of batch 32 whatever the data, 64² images
    /// without the random-crop shift, the tiny preset's narrow ResNet-18 without the stem's
    /// max-pool, pooled to 32 keypoints (where the switch and the objects are) beside the
    /// global average (what the view looks like: whether the light is still on), a
    /// two-level U-Net.
    Sim,
}

impl Preset {
    /// Its settings.
    pub fn config(self) -> TrainConfig {
        match self {
            Preset::Paper => TrainConfig::default(),
            Preset::Fast => TrainConfig {
                policy: PolicyConfig {
                    unet: UnetConfig {
                        down_dims: vec![64, 128, 256],
                        ..UnetConfig::default()
                    },
                    ..PolicyConfig::default()
                },
                ..TrainConfig::default()
            },
            Preset::Act => TrainConfig {
                policy: PolicyConfig {
                    model: ModelKind::Act,
                    ..PolicyConfig::default()
                },
                ..TrainConfig::default()
            },
            Preset::ActTiny => Preset::Tiny.config().with_small_act(),
            Preset::ActSim => Preset::Sim.config().with_small_act(),
            Preset::Sim => {
                let tiny = Preset::Tiny.config();
                TrainConfig {
                    batch_size: 32,
                    epochs: 20,
                    steps: Some(5000),
                    lr: 1e-3,
                    warmup_steps: 100,
                    // No random-crop shift: at 64 px a 2 px shift moves the switch by more than
                    // the press tolerance (BENCHMARKS.md: 23 % against 10 % on the same trials).
                    image_resize: 64,
                    image_crop: 64,
                    policy: PolicyConfig {
                        encoder_stem_maxpool: false,
                        // Keypoints and the average: 50 % against 33 % with keypoints alone
                        // on the same light-task data and trials (BENCHMARKS.md).
                        encoder_pooling: Pooling::SpatialSoftmaxAndAvg { keypoints: 32 },
                        unet: UnetConfig {
                            down_dims: vec![64, 128],
                            ..tiny.policy.unet.clone()
                        },
                        ..tiny.policy.clone()
                    },
                    ..tiny
                }
            }
            Preset::Tiny => TrainConfig {
                batch_size: 16,
                epochs: 30,
                lr: 1e-3,
                warmup_steps: 20,
                image_resize: 72,
                image_crop: 64,
                policy: PolicyConfig {
                    encoder_width: 16,
                    unet: UnetConfig {
                        down_dims: vec![32, 64],
                        kernel: 3,
                        groups: 8,
                        step_embed_dim: 32,
                    },
                    ..PolicyConfig::default()
                },
                ..TrainConfig::default()
            },
        }
    }
}

/// A training TOML that does not load.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: std::path::PathBuf,
    },
    /// The TOML does not parse or has unknown fields.
    #[error("training config: {reason}: {path:?}")]
    Parse {
        /// What is wrong.
        reason: String,
        /// The file.
        path: std::path::PathBuf,
    },
}

/// Writes `over` into `base`: a table into a table field by field, anything else in place. A
/// base table of one key that `over` does not name (an externally tagged enum's variant) is
/// replaced whole, so a variant never merges with another.
fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if !(b.len() == 1 && o.keys().any(|k| !b.contains_key(k))) =>
            {
                merge_toml(b, o)
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

impl TrainConfig {
    /// Reads a TOML; every field is optional and defaults to the paper's value.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        Self::from_file_over(path, &Self::default())
    }

    /// Reads a TOML whose fields override `base`'s (a preset's, say): tables merge field by
    /// field, so `[policy.unet] down_dims = [32, 64]` changes only that field; an enum given
    /// as a table of another variant (`encoder_pooling = { spatial_softmax = { … } }`)
    /// replaces the base's whole. Every field is optional; the ones not given keep `base`'s.
    pub fn from_file_over(path: &Path, base: &Self) -> Result<Self, ConfigError> {
        let parse = |reason: String| ConfigError::Parse {
            reason,
            path: path.to_path_buf(),
        };
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            source,
            path: path.to_path_buf(),
        })?;
        let over: toml::Table = toml::from_str(&text).map_err(|e| parse(e.to_string()))?;
        let mut merged = toml::Table::try_from(base).map_err(|e| parse(e.to_string()))?;
        merge_toml(&mut merged, over);
        let cfg: Self = merged.try_into().map_err(|e| parse(e.to_string()))?;
        if cfg.image_crop > cfg.image_resize || cfg.batch_size == 0 {
            return Err(ConfigError::Parse {
                reason: format!(
                    "image_crop {} must not exceed image_resize {}, batch_size must be ≥ 1",
                    cfg.image_crop, cfg.image_resize
                ),
                path: path.to_path_buf(),
            });
        }
        for (name, share) in [
            ("delta_state_dropout", cfg.delta_state_dropout),
            ("state_dropout", cfg.state_dropout),
        ] {
            if !(0.0..=1.0).contains(&share) {
                return Err(ConfigError::Parse {
                    reason: format!("{name} {share} must lie in 0..=1"),
                    path: path.to_path_buf(),
                });
            }
        }
        Ok(cfg)
    }

    /// Epochs a run makes of `steps_per_epoch` steps: `epochs`, or enough whole epochs for
    /// `steps` when that is set.
    pub fn epochs_for(&self, steps_per_epoch: u64) -> usize {
        match self.steps {
            Some(n) => n.div_ceil(steps_per_epoch.max(1)).max(1) as usize,
            None => self.epochs,
        }
    }

    /// The learning rate at optimiser step `step` of `total`: linear warm-up over
    /// `warmup_steps`, then cosine down to zero at `total`.
    pub fn lr_at(&self, step: u64, total: u64) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = total.saturating_sub(self.warmup_steps).max(1) as f64;
        let progress = ((step - self.warmup_steps) as f64 / span).min(1.0);
        self.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn paper_defaults() {
        let c = TrainConfig::default();
        assert_eq!((c.batch_size, c.epochs, c.warmup_steps), (64, 20, 500));
        assert_eq!(c.lr, 1e-4);
        assert_eq!(c.weight_decay, 1e-6);
        assert_eq!(c.ema.max_decay, 0.9999);
        assert_eq!(c.policy.unet.down_dims, vec![256, 512, 1024]);
        assert_eq!(c.policy.schedule.train_steps, 100);
        assert_eq!(c.policy.schedule.inference_steps, 10);
    }

    #[test]
    fn warmup_then_cosine() {
        let c = TrainConfig::default();
        assert_relative_eq!(c.lr_at(0, 10_000), 1e-4 / 500.0);
        assert_relative_eq!(c.lr_at(499, 10_000), 1e-4);
        assert_relative_eq!(c.lr_at(500, 10_000), 1e-4);
        assert_relative_eq!(c.lr_at(500 + 4750, 10_000), 0.5e-4, epsilon = 1e-12);
        assert!(c.lr_at(10_000, 10_000) < 1e-12);
    }

    #[test]
    fn a_step_budget_makes_whole_epochs() {
        let mut c = TrainConfig::default();
        assert_eq!(c.epochs_for(100), 20);
        c.steps = Some(250);
        assert_eq!(c.epochs_for(100), 3);
        assert_eq!(c.epochs_for(1000), 1);
    }

    #[test]
    fn ema_warms_up_to_its_cap() {
        let e = EmaConfig::default();
        assert_eq!(e.decay(0), 0.0);
        // 1 − 2^−0.75
        assert_relative_eq!(e.decay(1), 1.0 - 2f64.powf(-0.75), epsilon = 1e-12);
        assert!(e.decay(100) < e.decay(1000));
        assert_eq!(e.decay(100_000_000), 0.9999);
    }

    #[test]
    fn the_input_masks_zero_what_is_not_an_input() {
        let d = Tensor::from_slice(&[1f32, 2., 3., 4., 5.]).view([1, 5]);
        let values = |t: Tensor| Vec::<f32>::try_from(t.view([-1])).unwrap();
        let mut c = PolicyConfig::default();
        assert_eq!(values(c.delta_state_input(&d)), [1., 2., 3., 4., 5.]);
        c.delta_state_base_input = false;
        assert_eq!(values(c.delta_state_input(&d)), [0., 0., 0., 4., 5.]);
        c.delta_state_input = false;
        assert_eq!(values(c.delta_state_input(&d)), [0.; 5]);
        c.state_base_input = false;
        assert_eq!(values(c.state_input(&d)), [0., 0., 0., 4., 5.]);
        // Runs written before the field read as they were trained.
        let old: PolicyConfig = toml::from_str("delta_state_input = true").unwrap();
        assert!(old.delta_state_base_input);
    }

    #[test]
    fn toml_overrides_and_names_bad_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("train.toml");
        std::fs::write(&p, "epochs = 3\n[policy.unet]\ndown_dims = [64, 128]\n").unwrap();
        let c = TrainConfig::from_file(&p).unwrap();
        assert_eq!(c.epochs, 3);
        assert_eq!(c.policy.unet.down_dims, vec![64, 128]);
        assert_eq!(c.batch_size, 64);
        std::fs::write(&p, "epoch = 3\n").unwrap();
        let err = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("epoch") && err.contains("train.toml"), "{err}");
        std::fs::write(&p, "delta_state_dropout = 0.5\n").unwrap();
        assert_eq!(TrainConfig::from_file(&p).unwrap().delta_state_dropout, 0.5);
        std::fs::write(&p, "delta_state_dropout = 1.5\n").unwrap();
        let err = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("delta_state_dropout 1.5"), "{err}");
        std::fs::write(&p, "state_dropout = -0.1\n").unwrap();
        let err = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("state_dropout -0.1"), "{err}");
        assert_eq!(Preset::Tiny.config().image_crop, 64);
        // Over a preset: only the fields given change, a table field by field, and an enum's
        // other variant replaces the preset's.
        let sim = Preset::Sim.config();
        std::fs::write(&p, "delta_state_dropout = 0.5\nseed = 1\n").unwrap();
        let over = TrainConfig::from_file_over(&p, &sim).unwrap();
        assert_eq!(
            over,
            TrainConfig {
                delta_state_dropout: 0.5,
                seed: 1,
                ..sim.clone()
            }
        );
        std::fs::write(
            &p,
            "[policy]\nencoder_pooling = { spatial_softmax = { keypoints = 16 } }\n\
             [policy.unet]\ndown_dims = [32, 64]\n",
        )
        .unwrap();
        let over = TrainConfig::from_file_over(&p, &sim).unwrap();
        assert_eq!(
            over.policy.encoder_pooling,
            crate::Pooling::SpatialSoftmax { keypoints: 16 }
        );
        assert_eq!(over.policy.unet.down_dims, vec![32, 64]);
        assert_eq!(over.policy.unet.kernel, sim.policy.unet.kernel);
        assert_eq!(
            (over.steps, over.image_resize),
            (sim.steps, sim.image_resize)
        );
        std::fs::write(&p, "[policy]\nencoder_widht = 8\n").unwrap();
        let err = TrainConfig::from_file_over(&p, &sim)
            .unwrap_err()
            .to_string();
        assert!(err.contains("encoder_widht"), "{err}");
        // The closed-loop recipe: a step budget, whole 64² images, spatial keypoints.
        assert_eq!(sim.steps, Some(5000));
        assert_eq!(sim.epochs_for(192), 27);
        assert_eq!((sim.image_resize, sim.image_crop), (64, 64));
        assert!(!sim.policy.encoder_stem_maxpool);
        assert_eq!(
            sim.policy.encoder_pooling,
            Pooling::SpatialSoftmaxAndAvg { keypoints: 32 }
        );
    }
}
