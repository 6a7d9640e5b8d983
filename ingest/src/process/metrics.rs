//! Stage 6, metrics: what the frames say about the session (workspace, reach, lateral speed,
//! span), and the gate: every check of the quality table against the rig's limits.

use mumi_catalog::{Metric, Quality};
use mumi_kinematics::{lateral_speed_q99_mps, lateral_speeds_mps};
use nalgebra::{Point3, Vector3};

use super::FrameRow;
use crate::config::IngestConfig;

/// The frames' metrics into `quality`; `grid_span_s` is the grid's span.
pub(super) fn measure(
    frames: &[FrameRow],
    grid_span_s: f64,
    cfg: &IngestConfig,
    quality: &mut Quality,
) {
    quality.set(Metric::Duration, grid_span_s);
    let Some(first) = frames.first() else {
        return;
    };
    let b0 = first.base.translation();
    let displacement_m = frames
        .iter()
        .map(|f| (f.base.translation() - b0).norm())
        .fold(0.0, f64::max);
    quality.set(Metric::Displacement, displacement_m);
    let arm = Point3::from(Vector3::from(cfg.quality.arm_base_in_chest_m));
    let reach_m = frames
        .iter()
        .map(|f| (Point3::from(f.rel.translation.vector) - arm).norm())
        .fold(0.0, f64::max);
    quality.set(Metric::HandReach, reach_m);
    let bases: Vec<_> = frames.iter().map(|f| f.base).collect();
    let lateral_mps = lateral_speeds_mps(&bases, 1.0 / cfg.assembly.rate_hz);
    let lateral = lateral_speed_q99_mps(&lateral_mps);
    quality.set(Metric::LateralSpeed, lateral.unwrap_or(0.0));
}

/// The gate: `metric=value>limit` (or `<`) for each failed check, and `no_frames`.
pub(super) fn gate(quality: &Quality, no_frames: bool, cfg: &IngestConfig) -> Vec<String> {
    let mut reasons = quality.reasons(|m| cfg.quality.limit(m));
    if no_frames {
        reasons.push("no_frames".into());
    }
    reasons
}
