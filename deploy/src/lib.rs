//! Deployment (paper §IV-C, §IV-D): the asynchronous receding-horizon executor with state
//! matching, safety filters, and the robot backends (sim; AgileX Tracer 2.0 + Piper over
//! SocketCAN).
#![warn(missing_docs)]

pub mod can;
mod error;
pub mod piper;
pub mod tracer;

pub use crate::error::Error;
