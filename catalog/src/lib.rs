//! The catalog: Delta Lake tables of sessions, frames and labels under one root, their
//! versions and named snapshots, queries and the quality report (DESIGN.md §7).
//!
//! This crate holds no code yet: the ingest/catalog issue fills it.
