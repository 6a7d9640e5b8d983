//! The rig configuration (`--rig RIG.toml`): topic names, detection, anchoring, assembly and
//! the quality thresholds. Every section and field is optional; the defaults are the paper's
//! and DESIGN.md's.
//!
//! ```toml
//! [topics]
//! odometry = "/{node}/vio/odom"
//! [quality]                # any limit of mumi_catalog::METRICS, by its key
//! vio_sigma_max_mm = 30.0
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::anchor::AnchorConfig;
use crate::detect::DetectConfig;
use crate::{Error, Result};
use mumi_catalog::{Check, METRICS, Metric};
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

/// Quality limits (DESIGN.md §7): the rig's `[quality]` table sets the limit of any check of
/// [`mumi_catalog::METRICS`] by its key (`vio_sigma_max_mm`, `anchor_rms_max_mm`,
/// `anchor_rms_max_deg`, `board_detections_min`, `stamp_jump_max_ms`,
/// `dropped_frames_max_pct`, `displacement_max_m`, `hand_reach_max_m`,
/// `lateral_v_q99_max_mps`, `sync_max_ms`, `duration_min_s`); the table's default holds for
/// the others. A session beyond any limit is stored with `accepted = false` and the reason
/// `metric=value>limit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawQuality", into = "RawQuality")]
pub struct QualityConfig {
    /// Limits the rig sets, by the metric they bound.
    pub limits: BTreeMap<Metric, f64>,
    /// The arm base in the chest camera frame, m: where the robot's arm would be mounted
    /// relative to its body camera (below and ahead of it), for the hand-reach metric.
    /// Default (0, 0.3, 0.1).
    pub arm_base_in_chest_m: [f64; 3],
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            limits: BTreeMap::new(),
            arm_base_in_chest_m: [0.0, 0.3, 0.1],
        }
    }
}

/// The key of the one `[quality]` entry that is not a limit.
const ARM_BASE_KEY: &str = "arm_base_in_chest_m";

/// A `[quality]` entry as written: a limit, or the arm base point.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum RawEntry {
    Limit(f64),
    Point([f64; 3]),
}

type RawQuality = BTreeMap<String, RawEntry>;

impl TryFrom<RawQuality> for QualityConfig {
    type Error = String;

    fn try_from(raw: RawQuality) -> std::result::Result<Self, String> {
        let mut cfg = Self::default();
        for (key, entry) in raw {
            match (Metric::of_key(&key), entry) {
                (None, RawEntry::Point(p)) if key == ARM_BASE_KEY => cfg.arm_base_in_chest_m = p,
                (Some(m), RawEntry::Limit(v)) => {
                    cfg.limits.insert(m, v);
                }
                (None, _) if key != ARM_BASE_KEY => {
                    let keys: Vec<&str> = METRICS.iter().filter_map(|s| s.check.key()).collect();
                    return Err(format!(
                        "unknown field `{key}`, expected `{ARM_BASE_KEY}` or a limit: {}",
                        keys.join(", ")
                    ));
                }
                (_, _) => return Err(format!("`{key}` has the wrong type")),
            }
        }
        Ok(cfg)
    }
}

impl From<QualityConfig> for RawQuality {
    fn from(cfg: QualityConfig) -> Self {
        let mut raw: RawQuality = METRICS
            .iter()
            .filter_map(|s| {
                Some((
                    s.check.key()?.to_owned(),
                    RawEntry::Limit(cfg.limit(s.metric)),
                ))
            })
            .collect();
        raw.insert(
            ARM_BASE_KEY.into(),
            RawEntry::Point(cfg.arm_base_in_chest_m),
        );
        raw
    }
}

impl QualityConfig {
    /// The limit of a metric's check: the rig's, else the table's default (NaN for a metric
    /// without a check).
    pub fn limit(&self, m: Metric) -> f64 {
        self.limits
            .get(&m)
            .copied()
            .or_else(|| m.spec().check.default_limit())
            .unwrap_or(f64::NAN)
    }

    /// Each checked `sessions` column's limit, as the catalog stores it with each verdict
    /// ([`mumi_catalog::SessionRecord::quality_limits`]).
    pub fn limits_by_column(&self) -> std::collections::BTreeMap<String, f64> {
        self.thresholds()
            .into_iter()
            .map(|t| (t.column, t.limit))
            .collect()
    }

    /// Each checked `sessions` column with its limit, for the quality report.
    pub fn thresholds(&self) -> Vec<mumi_catalog::Threshold> {
        mumi_catalog::quality_columns()
            .into_iter()
            .filter(|(_, m, _)| !matches!(m.spec().check, Check::None))
            .map(|(column, m, _)| mumi_catalog::Threshold {
                column,
                unit: m.spec().unit,
                limit: self.limit(m),
                upper: m.spec().check.upper(),
            })
            .collect()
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
        assert_eq!(cfg.quality.limit(Metric::VioSigmaMax), 20.0);
        assert_eq!(cfg.quality.limit(Metric::SyncMax), 25.0);
        assert_eq!(cfg.topics.imu, "/{node}/imu");
        std::fs::write(&p, "[quality]\nvio_sigma = 20.0\n").unwrap();
        let err = IngestConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            err.contains("vio_sigma") && err.contains("rig.toml"),
            "{err}"
        );
        std::fs::write(&p, "[quality]\narm_base_in_chest_m = 2.0\n").unwrap();
        let err = IngestConfig::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("arm_base_in_chest_m"), "{err}");
        std::fs::write(&p, "[assembly]\nsavgol_window = 4\n").unwrap();
        let err = IngestConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            err.contains("window 4") && err.contains("rig.toml"),
            "{err}"
        );
    }
}
