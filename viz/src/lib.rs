//! Rerun recording helpers: the one place that names entity paths and archetypes, so every
//! stage's `.rrd` is laid out alike (DESIGN.md §8).
//!
//! This crate holds no code yet: the ingest issue's `--rrd` fills it.
