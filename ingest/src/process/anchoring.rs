//! Stage 4, anchoring: each node's VIO world tied to the board's frame by the robust weighted
//! mean of its board sightings, and the chest world from the hand world that follows.

use mumi_catalog::{Metric, Quality};
use mumi_kinematics::Trajectory;
use mumi_session::{Node, Recording};
use nalgebra::Isometry3;

use crate::anchor::{Anchor, robust_anchor_weighted};
use crate::config::IngestConfig;
use crate::detect::BoardObservation;

/// Anchor samples are weighted by `corners / distance^ANCHOR_WEIGHT_POW`: a board pose's
/// error grows with distance and shrinks with the corners seen.
const ANCHOR_WEIGHT_POW: f64 = 2.0;

/// Each node's anchor (`None` without its camera extrinsic or enough sightings); residuals
/// into `quality` (NaN without an anchor).
pub(super) fn anchor(
    rec: &Recording,
    vio: &[Trajectory; 2],
    boards: &[Vec<(i64, BoardObservation)>; 2],
    cfg: &IngestConfig,
    quality: &mut Quality,
) -> [Option<Anchor>; 2] {
    Node::ALL.map(|node| {
        let i = node as usize;
        let imu_from_camera = rec.node(node).imu_from_camera?;
        let samples = tag_samples(&vio[i], &imu_from_camera, &boards[i]);
        let anchor = robust_anchor_weighted(&samples, &cfg.anchor);
        let (mm, deg, outliers) = anchor.as_ref().map_or((f64::NAN, f64::NAN, 0), |a| {
            (a.rms_mm, a.rms_deg, a.outliers)
        });
        quality.set_node(Metric::AnchorRmsMm, i, mm);
        quality.set_node(Metric::AnchorRmsDeg, i, deg);
        quality.set_node(Metric::AnchorOutliers, i, outliers as f64);
        anchor
    })
}

/// Each board sighting as an anchor sample `T^{W_i}_{tag} = T^{W_i}_{I_i}(t) T^{I_i}_{C_i}
/// T^{C_i}_{tag}` (VIO interpolated at the image stamp; a sighting outside the VIO span is
/// left out), weighted by the board pose's expected precision: more corners, nearer, better.
pub(crate) fn tag_samples(
    vio: &Trajectory,
    imu_from_camera: &Isometry3<f64>,
    boards: &[(i64, BoardObservation)],
) -> Vec<(Isometry3<f64>, f64)> {
    boards
        .iter()
        .filter_map(|(t, b)| {
            let z = b.camera_from_board.translation.vector.norm().max(0.1);
            let w = b.corners as f64 / z.powf(ANCHOR_WEIGHT_POW);
            Some((vio.at(*t)? * imu_from_camera * b.camera_from_board, w))
        })
        .collect()
}

/// `T^{W_c}_{W_h}`, when both nodes are anchored.
pub(super) fn chest_world_from_hand_world(anchors: &[Option<Anchor>; 2]) -> Option<Isometry3<f64>> {
    match anchors {
        [Some(c), Some(h)] => Some(c.world_from_tag * h.world_from_tag.inverse()),
        _ => None,
    }
}
