//! Stage 5, assembly: on every grid stamp both nodes have, both cameras in the chest VIO
//! world (paper eq. 4), the chest and the chest-relative hand smoothed (Savitzky-Golay), the
//! base projected to SE(2), the gripper interpolated, and the picked images moved in.

use mumi_kinematics::{SavitzkyGolay, Se2, Trajectory};
use mumi_session::{ImageFrame, Recording, SessionMeta};
use nalgebra::Isometry3;

use super::FrameRow;
use super::grid::Picks;
use crate::config::AssemblyConfig;

/// One grid stamp with both cameras' poses in `W_c` and the images picked for it
/// (index, offset ms).
struct Aligned {
    t_ns: i64,
    chest: Isometry3<f64>,
    hand: Isometry3<f64>,
    chest_image: (usize, f64),
    hand_image: (usize, f64),
}

/// What assembly needs besides the recording.
pub(super) struct Inputs<'a> {
    pub grid: &'a [i64],
    pub picks: &'a [Picks; 2],
    pub vio: &'a [Trajectory; 2],
    pub chest_world_from_hand_world: Option<Isometry3<f64>>,
    pub fingers: &'a [(i64, f64)],
}

/// The frames (none without an anchor for both nodes or their camera extrinsics); consumes
/// the recording's image bytes.
pub(super) fn assemble(rec: &mut Recording, x: &Inputs, cfg: &AssemblyConfig) -> Vec<FrameRow> {
    let (Some(wc_from_wh), Some(ic_from_cc), Some(ih_from_ch)) = (
        x.chest_world_from_hand_world,
        rec.chest.imu_from_camera,
        rec.hand.imu_from_camera,
    ) else {
        return Vec::new();
    };
    let mut rows: Vec<Aligned> = Vec::new();
    for (k, &t) in x.grid.iter().enumerate() {
        let (Some(ci), Some(hi)) = (x.picks[0][k], x.picks[1][k]) else {
            continue;
        };
        let (Some(wc_from_ic), Some(wh_from_ih)) = (x.vio[0].at(t), x.vio[1].at(t)) else {
            continue;
        };
        rows.push(Aligned {
            t_ns: t,
            chest: wc_from_ic * ic_from_cc,
            hand: wc_from_wh * wh_from_ih * ih_from_ch,
            chest_image: ci,
            hand_image: hi,
        });
    }
    let stamps: Vec<i64> = rows.iter().map(|r| r.t_ns).collect();
    let (chest_s, rel_s) = smoothed(&rows, &stamps, cfg);
    let gripper = gripper_series(x.fingers, &stamps, rec.meta.as_ref());
    let mut chest_images = std::mem::take(&mut rec.chest.images);
    let mut hand_images = std::mem::take(&mut rec.hand.images);
    // An image two grid stamps share is copied for the first, moved for the last (an image
    // left in its file is only its place, copied either way).
    let take = |imgs: &mut Vec<ImageFrame>, i: usize, next_same: bool| {
        if next_same {
            imgs[i].clone()
        } else {
            let data = std::mem::take(&mut imgs[i].data);
            ImageFrame {
                data,
                ..imgs[i].clone()
            }
        }
    };
    let mut frames = Vec::with_capacity(rows.len());
    for (k, r) in rows.iter().enumerate() {
        let chest = chest_s.poses()[k];
        let rel = rel_s.poses()[k];
        let next = rows.get(k + 1);
        let next_c = next.is_some_and(|n| n.chest_image.0 == r.chest_image.0);
        let next_h = next.is_some_and(|n| n.hand_image.0 == r.hand_image.0);
        frames.push(FrameRow {
            frame_index: k as u32,
            t_ns: r.t_ns,
            chest,
            hand: chest * rel,
            rel,
            base: Se2::from_camera_pose(&chest),
            gripper: gripper[k],
            chest_image: take(&mut chest_images, r.chest_image.0, next_c),
            hand_image: take(&mut hand_images, r.hand_image.0, next_h),
            chest_image_dt_ms: r.chest_image.1,
            hand_image_dt_ms: r.hand_image.1,
        });
    }
    frames
}

/// The pose sequences the labels use, smoothed: the chest (base) and the chest-relative hand,
/// whose motion is free of the walking the world-frame hand has.
fn smoothed(rows: &[Aligned], stamps: &[i64], cfg: &AssemblyConfig) -> (Trajectory, Trajectory) {
    let chest = Trajectory::new(stamps.to_vec(), rows.iter().map(|r| r.chest).collect())
        .unwrap_or_default();
    let rel = Trajectory::new(
        stamps.to_vec(),
        rows.iter().map(|r| r.chest.inverse() * r.hand).collect(),
    )
    .unwrap_or_default();
    match SavitzkyGolay::new(cfg.savgol_window, cfg.savgol_order) {
        Ok(sg) => (sg.smooth_trajectory(&chest), sg.smooth_trajectory(&rel)),
        Err(_) => (chest, rel),
    }
}

/// Gripper aperture at each stamp: fingertip distances interpolated between detections (held
/// at the ends), mapped by the calibration, clamped to `[0, 1]`; NaN without any detection.
fn gripper_series(fingers: &[(i64, f64)], stamps: &[i64], meta: Option<&SessionMeta>) -> Vec<f64> {
    let Some(meta) = meta else {
        return vec![f64::NAN; stamps.len()];
    };
    let mut f: Vec<(i64, f64)> = fingers
        .iter()
        .copied()
        .filter(|(_, d)| d.is_finite())
        .collect();
    f.sort_by_key(|x| x.0);
    if f.is_empty() {
        return vec![f64::NAN; stamps.len()];
    }
    stamps
        .iter()
        .map(|&t| {
            let j = f.partition_point(|x| x.0 < t);
            let d = match (j.checked_sub(1).map(|i| f[i]), f.get(j)) {
                (Some(a), Some(b)) if b.0 > a.0 => {
                    a.1 + (b.1 - a.1) * (t - a.0) as f64 / (b.0 - a.0) as f64
                }
                (Some(a), _) => a.1,
                (None, Some(b)) => b.1,
                (None, None) => f64::NAN,
            };
            meta.aperture(d)
        })
        .collect()
}
