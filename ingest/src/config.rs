//! The rig configuration (`--rig RIG.toml`): topic names, detection, anchoring, assembly and
//! the quality thresholds. Every section and field is optional; the defaults are the paper's
//! and DESIGN.md's.
//!
//! ```toml
//! [topics]
//! odometry = "/{node}/vio/odom"
//! [quality]
//! vio_sigma_max_mm = 30.0
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::anchor::AnchorConfig;
use crate::detect::DetectConfig;
use crate::{Error, Result};
use mumi_session::TopicNames;

/// Resampling and smoothing (§III-F).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AssemblyConfig {
    /// Output rate, Hz. Default 10.
    pub rate_hz: f64,
    /// Savitzky-Golay window on the 10 Hz pose sequences (the chest and the chest-relative
    /// hand), samples (odd). Default 5: 7 smooths the fixtures' noise a little better but bends
    /// motions twice as fast as the paper's operators.
    pub savgol_window: usize,
    /// Savitzky-Golay polynomial order. Default 2.
    pub savgol_order: usize,
}

impl Default for AssemblyConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            savgol_window: 5,
            savgol_order: 2,
        }
    }
}

/// Quality thresholds (DESIGN.md §7); a session beyond any is stored with
/// `accepted = false` and the reason `metric=value>threshold`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QualityConfig {
    /// Largest VIO position sigma of a node, mm. Default 50.
    pub vio_sigma_max_mm: f64,
    /// Largest anchoring residual RMS, mm. Default 30 (the paper measured 12.1).
    pub anchor_rms_max_mm: f64,
    /// Largest anchoring residual RMS, degrees. Default 2 (the paper measured 0.86).
    pub anchor_rms_max_deg: f64,
    /// Fewest board detections per node, among the frames ingest looks at. Default 10.
    pub board_detections_min: usize,
    /// Largest base displacement from the first frame, m (the workspace). Default 4.
    pub displacement_max_m: f64,
    /// The arm base in the chest camera frame, m: where the robot's arm would be mounted
    /// relative to its body camera (below and ahead of it). Default (0, 0.3, 0.1).
    pub arm_base_in_chest_m: [f64; 3],
    /// Largest hand distance from the arm base, m (Piper: 0.627). Default 0.627.
    pub hand_reach_max_m: f64,
    /// Largest image-to-grid offset, ms (30 Hz nearest neighbour: ≤ 16.7). Default 25.
    pub sync_max_ms: f64,
    /// Largest 0.99-quantile of the base's lateral speed, m/s. Default 0.15: the paper
    /// expects under 0.03 for forward/backward/turn-in-place gaits, but a chest camera ahead
    /// of the turning axis moves sideways when the operator turns (0.11 in the fixtures).
    pub lateral_v_q99_max_mps: f64,
    /// Largest stamp gap beyond a stream's period, ms. Default 250.
    pub stamp_jump_max_ms: f64,
    /// Largest share of camera frames missing, %. Default 10.
    pub dropped_frames_max_pct: f64,
    /// Shortest span both nodes cover, s. Default 2.
    pub duration_min_s: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            vio_sigma_max_mm: 50.0,
            anchor_rms_max_mm: 30.0,
            anchor_rms_max_deg: 2.0,
            board_detections_min: 10,
            displacement_max_m: 4.0,
            arm_base_in_chest_m: [0.0, 0.3, 0.1],
            hand_reach_max_m: 0.627,
            sync_max_ms: 25.0,
            lateral_v_q99_max_mps: 0.15,
            stamp_jump_max_ms: 250.0,
            dropped_frames_max_pct: 10.0,
            duration_min_s: 2.0,
        }
    }
}

impl QualityConfig {
    /// Each thresholded `sessions` column with its limit, for the quality report.
    pub fn thresholds(&self) -> Vec<mumi_catalog::Threshold> {
        let t = |column: String, limit: f64, upper: bool| mumi_catalog::Threshold {
            column,
            limit,
            upper,
        };
        let mut out = Vec::new();
        for node in ["chest", "hand"] {
            out.push(t(
                format!("vio_sigma_max_mm_{node}"),
                self.vio_sigma_max_mm,
                true,
            ));
            out.push(t(
                format!("anchor_rms_mm_{node}"),
                self.anchor_rms_max_mm,
                true,
            ));
            out.push(t(
                format!("anchor_rms_deg_{node}"),
                self.anchor_rms_max_deg,
                true,
            ));
            out.push(t(
                format!("board_detections_{node}"),
                self.board_detections_min as f64,
                false,
            ));
            out.push(t(
                format!("stamp_jump_ms_{node}"),
                self.stamp_jump_max_ms,
                true,
            ));
            out.push(t(
                format!("dropped_frames_pct_{node}"),
                self.dropped_frames_max_pct,
                true,
            ));
        }
        out.push(t("displacement_m".into(), self.displacement_max_m, true));
        out.push(t("hand_reach_max_m".into(), self.hand_reach_max_m, true));
        out.push(t(
            "lateral_v_q99_mps".into(),
            self.lateral_v_q99_max_mps,
            true,
        ));
        out.push(t("sync_max_ms".into(), self.sync_max_ms, true));
        out.push(t("duration_s".into(), self.duration_min_s, false));
        out
    }
}

/// Everything ingest can be told about a rig.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestConfig {
    /// Topic names. Default: DESIGN.md §5's.
    pub topics: TopicNames,
    /// Fiducial detection.
    pub detect: DetectConfig,
    /// Anchor averaging.
    pub anchor: AnchorConfig,
    /// Resampling and smoothing.
    pub assembly: AssemblyConfig,
    /// Quality thresholds.
    pub quality: QualityConfig,
}

impl IngestConfig {
    /// Reads a rig TOML; errors name the file and what is wrong in it.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            source,
            path: path.to_path_buf(),
        })?;
        let cfg: Self = toml::from_str(&text).map_err(|e| Error::Rig {
            reason: e.to_string(),
            path: path.to_path_buf(),
        })?;
        if !(cfg.assembly.rate_hz > 0.0 && cfg.assembly.rate_hz <= 100.0) {
            return Err(Error::Rig {
                reason: format!(
                    "assembly.rate_hz = {} must lie in (0, 100]",
                    cfg.assembly.rate_hz
                ),
                path: path.to_path_buf(),
            });
        }
        kinematics_check(&cfg).map_err(|reason| Error::Rig {
            reason,
            path: path.to_path_buf(),
        })?;
        Ok(cfg)
    }
}

fn kinematics_check(cfg: &IngestConfig) -> std::result::Result<(), String> {
    mumi_kinematics::SavitzkyGolay::new(cfg.assembly.savgol_window, cfg.assembly.savgol_order)
        .map(|_| ())
        .map_err(|e| format!("assembly: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_toml_keeps_defaults_and_names_bad_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rig.toml");
        std::fs::write(
            &p,
            "[quality]\nvio_sigma_max_mm = 20.0\n[topics]\nimu = \"/{node}/imu\"\n",
        )
        .unwrap();
        let cfg = IngestConfig::from_file(&p).unwrap();
        assert_eq!(cfg.quality.vio_sigma_max_mm, 20.0);
        assert_eq!(cfg.quality.sync_max_ms, 25.0);
        assert_eq!(cfg.topics.imu, "/{node}/imu");
        std::fs::write(&p, "[quality]\nvio_sigma = 20.0\n").unwrap();
        let err = IngestConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            err.contains("vio_sigma") && err.contains("rig.toml"),
            "{err}"
        );
        std::fs::write(&p, "[assembly]\nsavgol_window = 4\n").unwrap();
        let err = IngestConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            err.contains("window 4") && err.contains("rig.toml"),
            "{err}"
        );
    }
}
