//! The action representation (paper §IV-A): encoding labels from decoupled trajectories and
//! decoding chunks back into trajectories, label variants, chunking and normalisation.
//!
//! This crate holds no code yet: the labeling/training issue fills it.
