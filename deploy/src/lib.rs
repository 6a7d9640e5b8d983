//! Deployment (paper §IV-C, §IV-D): the asynchronous receding-horizon executor with state
//! matching, safety filters, and the robot backends (sim; AgileX Tracer 2.0 + Piper over
//! SocketCAN).
//!
//! This crate holds no code yet: the deploy issue fills it.
