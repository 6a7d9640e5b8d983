//! Training and inference of the cross-view diffusion policy, with tch (libtorch 2.13).
//!
//! ## Concepts
//!
//! ### Devices
//! Every entry point takes a [`DeviceChoice`]: `auto` picks CUDA when libtorch sees a GPU and
//! the CPU otherwise; `cpu` and `cuda` force one. The CPU libtorch that `scripts/setup.sh`
//! installs has no CUDA half, so `auto` is the CPU there.
#![warn(missing_docs)]

mod device;

pub use crate::device::{DeviceChoice, DeviceError};
