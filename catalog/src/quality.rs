//! The quality metrics of a session (DESIGN.md §7), one table: each metric's column, unit,
//! scope (the session, or each node), number kind, and the gate's check (which side fails,
//! the rig key of its limit, the default limit). The `sessions` schema, ingest's gate and its
//! reject reasons, the rig config's `[quality]` keys and the report's thresholds are all read
//! from [`METRICS`], so adding a metric is one entry there (and the code that measures it).
//!
//! A per-node metric has a column per node, `{name}_chest` and `{name}_hand`; values are kept
//! in [`Quality`], NaN where a metric could not be computed (stored null).

use std::collections::BTreeMap;

/// The nodes a per-node metric has a column for, in order.
pub const NODES: [&str; 2] = ["chest", "hand"];

/// Whether a metric is one number per session or one per node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// One value per session.
    Session,
    /// One value per node (chest, hand).
    Node,
}

/// How a metric's values are stored and printed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A measurement: a float column, printed to 3 decimals in reasons.
    Real,
    /// A count: an integer column, printed as an integer.
    Count,
}

/// Which side of its limit fails a metric at the gate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Check {
    /// Reported only.
    None,
    /// Fails above the limit.
    Max {
        /// The `[quality]` key that sets the limit in a rig TOML; `None` for a fixed limit.
        key: Option<&'static str>,
        /// The limit without a rig setting.
        default: f64,
    },
    /// Fails below the limit.
    Min {
        /// The `[quality]` key that sets the limit in a rig TOML; `None` for a fixed limit.
        key: Option<&'static str>,
        /// The limit without a rig setting.
        default: f64,
    },
}

impl Check {
    /// The rig key of the limit, when it has one.
    pub fn key(&self) -> Option<&'static str> {
        match self {
            Check::None => None,
            Check::Max { key, .. } | Check::Min { key, .. } => *key,
        }
    }

    /// The limit without a rig setting.
    pub fn default_limit(&self) -> Option<f64> {
        match self {
            Check::None => None,
            Check::Max { default, .. } | Check::Min { default, .. } => Some(*default),
        }
    }

    /// Whether values above the limit fail (`false`: below).
    pub fn upper(&self) -> bool {
        matches!(self, Check::Max { .. })
    }
}

/// The gate's one comparison: `value` fails `limit` when above it for an upper bound, below
/// it for a lower one (a NaN, a value that could not be computed, fails neither).
pub(crate) fn fails(upper: bool, value: f64, limit: f64) -> bool {
    if upper { value > limit } else { value < limit }
}

/// One entry of the quality table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricSpec {
    /// The metric.
    pub metric: Metric,
    /// The column name (per node: its prefix).
    pub name: &'static str,
    /// The unit, as printed (empty for a count).
    pub unit: &'static str,
    /// One value per session or per node.
    pub scope: Scope,
    /// Float or count.
    pub kind: Kind,
    /// The gate's check.
    pub check: Check,
    /// What it measures.
    pub doc: &'static str,
}

const fn max(key: &'static str, default: f64) -> Check {
    Check::Max {
        key: Some(key),
        default,
    }
}

const fn min(key: &'static str, default: f64) -> Check {
    Check::Min {
        key: Some(key),
        default,
    }
}

/// Fails on any occurrence.
const NONE_ALLOWED: Check = Check::Max {
    key: None,
    default: 0.0,
};

/// The quality table: one line per metric declares the `Metric` variant and its
/// [`MetricSpec`]; the order is the gate's (per-node checks first, node by node, then the
/// session's), so reasons keep one order.
macro_rules! quality_table {
    ($($(#[doc = $doc:literal])+ $id:ident: $name:literal, $unit:literal, $scope:ident, $kind:ident, $check:expr;)+) => {
        /// A session quality metric: an entry of [`METRICS`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub enum Metric {
            $($(#[doc = $doc])+ $id,)+
        }

        /// Every quality metric, in the gate's order.
        pub const METRICS: &[MetricSpec] = &[$(MetricSpec {
            metric: Metric::$id,
            name: $name,
            unit: $unit,
            scope: Scope::$scope,
            kind: Kind::$kind,
            check: $check,
            doc: concat!($($doc),+),
        },)+];
    };
}

quality_table! {
    /// Largest VIO position sigma.
    VioSigmaMax: "vio_sigma_max_mm", "mm", Node, Real, max("vio_sigma_max_mm", 50.0);
    /// Anchoring residual RMS, position (the paper measured 12.1 mm).
    AnchorRmsMm: "anchor_rms_mm", "mm", Node, Real, max("anchor_rms_max_mm", 30.0);
    /// Anchoring residual RMS, rotation (the paper measured 0.86°).
    AnchorRmsDeg: "anchor_rms_deg", "°", Node, Real, max("anchor_rms_max_deg", 2.0);
    /// Largest stamp gap beyond a stream's median period, over images, IMU and VIO.
    StampJump: "stamp_jump_ms", "ms", Node, Real, max("stamp_jump_max_ms", 250.0);
    /// Camera frames missing against the median rate.
    DroppedFrames: "dropped_frames_pct", "%", Node, Real, max("dropped_frames_max_pct", 10.0);
    /// Board detections among the images ingest looks at.
    BoardDetections: "board_detections", "", Node, Count, min("board_detections_min", 10.0);
    /// Stamps that ran backwards, over all streams.
    StampsBackwards: "stamps_backwards", "", Node, Count, NONE_ALLOWED;
    /// Stamps equal to the one before (a stuck or zeroed clock), over all streams, % of steps.
    StampsRepeated: "stamps_repeated_pct", "%", Node, Real, max("stamps_repeated_max_pct", 5.0);
    /// VIO poses that were not finite.
    NanPoses: "nan_poses", "", Node, Count, NONE_ALLOWED;
    /// Images that did not decode.
    BadImages: "bad_images", "", Node, Count, NONE_ALLOWED;
    /// 95th percentile of the VIO position sigma.
    VioSigmaP95: "vio_sigma_p95_mm", "mm", Node, Real, Check::None;
    /// Anchor samples rejected as outliers.
    AnchorOutliers: "anchor_outliers", "", Node, Count, Check::None;
    /// Largest base distance from the first frame (the workspace).
    Displacement: "displacement_m", "m", Session, Real, max("displacement_max_m", 4.0);
    /// Largest hand distance from the arm base (Piper: 0.627 m).
    HandReach: "hand_reach_max_m", "m", Session, Real, max("hand_reach_max_m", 0.627);
    /// 0.99-quantile of the base's lateral speed (`mumi_kinematics::lateral_speed_q99_mps`); the
    /// paper expects under 0.03 m/s, but a chest camera ahead of the turning axis moves
    /// sideways when the operator turns (0.11 in the fixtures), so the limit is 0.15.
    LateralSpeed: "lateral_v_q99_mps", "m/s", Session, Real, max("lateral_v_q99_max_mps", 0.15);
    /// Largest image-to-grid offset (30 Hz nearest neighbour: ≤ 16.7 ms).
    SyncMax: "sync_max_ms", "ms", Session, Real, max("sync_max_ms", 25.0);
    /// Span of the frame grid both nodes cover.
    Duration: "duration_s", "s", Session, Real, min("duration_min_s", 2.0);
    /// Fingertip detections among the hand images looked at.
    GripperDetections: "gripper_detections", "", Session, Count, Check::None;
}

impl Metric {
    /// Its entry of [`METRICS`].
    pub fn spec(self) -> &'static MetricSpec {
        &METRICS[self as usize]
    }

    /// Its column name, for `node` (an index into [`NODES`]) when it is per node.
    pub fn column(self, node: Option<usize>) -> String {
        let s = self.spec();
        match (s.scope, node) {
            (Scope::Node, Some(n)) => format!("{}_{}", s.name, NODES[n]),
            _ => s.name.to_owned(),
        }
    }

    /// The metric a rig `[quality]` key sets the limit of.
    pub fn of_key(key: &str) -> Option<Self> {
        METRICS
            .iter()
            .find(|s| s.check.key() == Some(key))
            .map(|s| s.metric)
    }

    /// The reject reason of `value` against `limit`, `column=value>limit` (or `<` for a lower
    /// bound), when it fails; a NaN (not computed) fails nothing here, the checks that need
    /// it (board detections, frames) name the cause.
    pub fn reason(self, node: Option<usize>, value: f64, limit: f64) -> Option<String> {
        let s = self.spec();
        let op = if s.check.upper() { '>' } else { '<' };
        if !fails(s.check.upper(), value, limit) || matches!(s.check, Check::None) {
            return None;
        }
        let column = self.column(node);
        Some(match s.kind {
            Kind::Real => format!("{column}={value:.3}{op}{limit}"),
            Kind::Count => format!("{column}={}{op}{limit}", value as i64),
        })
    }
}

/// Every metric column: (name, metric, node index for a per-node one), in table order.
pub fn quality_columns() -> Vec<(String, Metric, Option<usize>)> {
    METRICS
        .iter()
        .flat_map(|s| {
            let nodes: Vec<Option<usize>> = match s.scope {
                Scope::Session => vec![None],
                Scope::Node => (0..NODES.len()).map(Some).collect(),
            };
            nodes
                .into_iter()
                .map(move |n| (s.metric.column(n), s.metric, n))
        })
        .collect()
}

/// A session's quality values: per metric one number, or one per node; 0 until measured,
/// NaN where it could not be (stored null).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Quality {
    values: BTreeMap<(Metric, Option<usize>), f64>,
}

impl Quality {
    /// A session metric's value (0 when never set).
    pub fn get(&self, m: Metric) -> f64 {
        self.at(m, None)
    }

    /// A per-node metric's value for node `n` (an index into [`NODES`]; 0 when never set).
    pub fn node(&self, m: Metric, n: usize) -> f64 {
        self.at(m, Some(n))
    }

    /// Sets a session metric.
    pub fn set(&mut self, m: Metric, value: f64) {
        self.values.insert((m, None), value);
    }

    /// Sets a per-node metric for node `n`.
    pub fn set_node(&mut self, m: Metric, n: usize, value: f64) {
        self.values.insert((m, Some(n)), value);
    }

    fn at(&self, m: Metric, n: Option<usize>) -> f64 {
        let n = match m.spec().scope {
            Scope::Session => None,
            Scope::Node => n,
        };
        self.values.get(&(m, n)).copied().unwrap_or(0.0)
    }

    /// Every value with its column, in table order.
    pub fn columns(&self) -> Vec<(String, Metric, Option<usize>, f64)> {
        quality_columns()
            .into_iter()
            .map(|(c, m, n)| (c, m, n, self.at(m, n)))
            .collect()
    }

    /// Every failed check, node by node for per-node metrics and then the session's, with
    /// `limit(metric)` giving each checked metric's limit.
    pub fn reasons(&self, limit: impl Fn(Metric) -> f64) -> Vec<String> {
        let checked = METRICS.iter().filter(|s| !matches!(s.check, Check::None));
        let per_node = (0..NODES.len()).flat_map(|n| {
            checked
                .clone()
                .filter(|s| s.scope == Scope::Node)
                .map(move |s| (s.metric, Some(n)))
        });
        let session = checked
            .clone()
            .filter(|s| s.scope == Scope::Session)
            .map(|s| (s.metric, None));
        per_node
            .chain(session)
            .filter_map(|(m, n)| m.reason(n, self.at(m, n), limit(m)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_indexed_by_its_metrics_and_its_keys_are_unique() {
        for (i, s) in METRICS.iter().enumerate() {
            assert_eq!(s.metric as usize, i, "{}", s.name);
            assert_eq!(s.metric.spec().name, s.name);
            if let Some(k) = s.check.key() {
                assert_eq!(Metric::of_key(k), Some(s.metric), "{k}");
            }
        }
        let mut columns: Vec<String> = quality_columns().into_iter().map(|c| c.0).collect();
        let n = columns.len();
        columns.sort();
        columns.dedup();
        assert_eq!(columns.len(), n);
        assert!(columns.contains(&"anchor_rms_mm_hand".to_string()));
        assert!(columns.contains(&"lateral_v_q99_mps".to_string()));
    }

    #[test]
    fn reasons_name_column_value_and_limit_in_the_gates_order() {
        let mut q = Quality::default();
        q.set(Metric::Duration, 5.0);
        q.set_node(Metric::BoardDetections, 0, 0.0);
        q.set_node(Metric::BoardDetections, 1, 12.0);
        q.set_node(Metric::AnchorRmsMm, 1, 41.25);
        q.set_node(Metric::AnchorRmsMm, 0, f64::NAN);
        q.set_node(Metric::StampsBackwards, 1, 3.0);
        q.set(Metric::SyncMax, 30.0);
        let limit = |m: Metric| m.spec().check.default_limit().unwrap_or(f64::NAN);
        assert_eq!(
            q.reasons(limit),
            [
                "board_detections_chest=0<10",
                "anchor_rms_mm_hand=41.250>30",
                "stamps_backwards_hand=3>0",
                "sync_max_ms=30.000>25",
            ]
        );
    }
}
