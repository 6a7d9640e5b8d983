//! Training and inference of the cross-view diffusion policy, with tch (libtorch 2.13).
//!
//! ## Concepts
//!
//! ### Diffusion
//! [`Schedule`]: `K = 100` squaredcos_cap_v2 betas, ε-prediction, DDIM (η = 0) on 10 evenly
//! spaced steps with the final ᾱ set to one, clean samples clipped to the normalised range.
//!
//! ### Devices
//! Every entry point takes a [`DeviceChoice`]: `auto` picks CUDA when libtorch sees a GPU and
//! the CPU otherwise; `cpu` and `cuda` force one. The CPU libtorch that `scripts/setup.sh`
//! installs has no CUDA half, so `auto` is the CPU there.
#![warn(missing_docs)]

mod act;
mod batch;
mod bench;
mod budget;
mod config;
mod dataset;
mod device;
mod ema;
mod error;
mod eval;
mod inference;
mod net;
mod policy;
mod resnet;
mod run;
mod schedule;
mod trainer;
mod unet;

pub use crate::{
    act::Act,
    batch::Batch,
    bench::{
        LatencyReport, TORCH_REFERENCE_PY, TorchComparison, TorchReference, bench_predict,
        compare_pytorch, unit_stats,
    },
    budget::{BudgetReport, BudgetTry, candidates, fit_budget},
    config::{ActConfig, ConfigError, EmaConfig, ModelKind, PolicyConfig, Preset, TrainConfig},
    dataset::{DataSource, Dataset, DecodeProgress, SessionSpan, Split, crop, decode_chw},
    device::{DeviceChoice, DeviceError},
    ema::Ema,
    error::Error,
    eval::{GRIPPER_EVENT_APERTURE, GripperEventMetrics, OfflineMetrics, PoseErrors, evaluate},
    inference::{Consensus, Observation, Policy, Precision, PredictTiming, Prediction},
    net::Net,
    policy::DiffusionPolicy,
    resnet::{BasicBlock, EncoderShape, FEATURES, Pooling, ResNet18Gn, spatial_softmax},
    run::{
        EpochMetrics, MODEL_FILE, Progress, RUN_JSON, RunInfo, STATE_FILE, TRAINING_VERSION,
        state_file,
    },
    schedule::{Schedule, ScheduleConfig},
    trainer::{Event, TrainOptions, train},
    unet::{ConditionalUnet1d, Conv1dBlock, FilmResBlock, UnetConfig, sinusoidal_embedding},
};

/// Tests that seed or draw from libtorch's one global generator (a network's initial weights
/// included) hold this lock, so that a test's seed fixes what it draws: the harness runs
/// tests on threads that share the generator.
#[cfg(test)]
pub(crate) fn torch_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
