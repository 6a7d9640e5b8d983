//! The `mumi.session` MCAP metadata record: what the rig knows about a session that the
//! message streams do not say (task, operator, the board and the fingertip markers).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Name of the MCAP metadata record.
pub const SESSION_RECORD: &str = "mumi.session";

/// The ChArUco board: an OpenCV predefined dictionary, squares and lengths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoardSpec {
    /// OpenCV predefined dictionary name, e.g. `DICT_4X4_50`.
    pub dictionary: String,
    /// Squares along the board's x axis.
    pub squares_x: u32,
    /// Squares along the board's y axis.
    pub squares_y: u32,
    /// Side of a chessboard square, m.
    pub square_m: f64,
    /// Side of an ArUco marker inside a square, m.
    pub marker_m: f64,
}

/// The session metadata record, typed. Unknown keys are kept in `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionMeta {
    /// Task name, e.g. `tea_bag_placement`.
    pub task: String,
    /// Who demonstrated.
    pub operator: String,
    /// The static ChArUco board that anchors the two VIO worlds.
    pub board: BoardSpec,
    /// ArUco ids of the two fingertip markers (same dictionary as the board).
    pub finger_marker_ids: [i32; 2],
    /// Side of a fingertip marker's black square, m.
    pub finger_marker_m: f64,
    /// Fingertip marker centre distance with the gripper fully open, m (aperture 1).
    pub gripper_open_m: f64,
    /// Fingertip marker centre distance with the gripper closed, m (aperture 0).
    pub gripper_closed_m: f64,
    /// Rig identifier, e.g. `mobile-umi/1`.
    pub rig: String,
    /// Keys this version does not know, kept verbatim.
    pub extra: BTreeMap<String, String>,
}

impl SessionMeta {
    /// Parses the record's key/value map; `path` names the file for errors.
    pub fn from_record(map: &BTreeMap<String, String>, path: &Path) -> Result<Self> {
        let mut rest = map.clone();
        let mut take = |field: &'static str| -> Result<String> {
            rest.remove(field).ok_or_else(|| Error::Metadata {
                field: field.into(),
                reason: "missing".into(),
                path: path.to_path_buf(),
            })
        };
        let bad = |field: &str, value: &str, why: &str| Error::Metadata {
            field: field.into(),
            reason: format!("{value:?}: {why}"),
            path: path.to_path_buf(),
        };
        let num = |field: &'static str, value: String| -> Result<f64> {
            match value.trim().parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
                _ => Err(bad(field, &value, "expected a positive number")),
            }
        };
        let count = |field: &'static str, value: String| -> Result<u32> {
            match value.trim().parse::<u32>() {
                Ok(v) if v >= 2 => Ok(v),
                _ => Err(bad(field, &value, "expected an integer ≥ 2")),
            }
        };
        let task = take("task")?;
        let operator = take("operator").unwrap_or_default();
        let board = BoardSpec {
            dictionary: take("board_dictionary")?,
            squares_x: count("board_squares_x", take("board_squares_x")?)?,
            squares_y: count("board_squares_y", take("board_squares_y")?)?,
            square_m: num("board_square_m", take("board_square_m")?)?,
            marker_m: num("board_marker_m", take("board_marker_m")?)?,
        };
        if board.marker_m >= board.square_m {
            return Err(bad(
                "board_marker_m",
                &board.marker_m.to_string(),
                "must be smaller than board_square_m",
            ));
        }
        let ids_text = take("finger_marker_ids")?;
        let ids: Vec<i32> = ids_text
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect();
        let finger_marker_ids = match ids.as_slice() {
            [a, b] if a != b && *a >= 0 && *b >= 0 => [*a, *b],
            _ => {
                return Err(bad(
                    "finger_marker_ids",
                    &ids_text,
                    "expected two distinct ids, e.g. \"40,41\"",
                ));
            }
        };
        let finger_marker_m = num("finger_marker_m", take("finger_marker_m")?)?;
        let gripper_open_m = num("gripper_open_m", take("gripper_open_m")?)?;
        let gripper_closed_m = num("gripper_closed_m", take("gripper_closed_m")?)?;
        if gripper_open_m <= gripper_closed_m {
            return Err(bad(
                "gripper_open_m",
                &gripper_open_m.to_string(),
                "must exceed gripper_closed_m",
            ));
        }
        let rig = take("rig").unwrap_or_default();
        Ok(Self {
            task,
            operator,
            board,
            finger_marker_ids,
            finger_marker_m,
            gripper_open_m,
            gripper_closed_m,
            rig,
            extra: rest,
        })
    }

    /// The record's key/value map, as the rig writes it.
    pub fn to_record(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        let mut put = |k: &str, v: String| {
            map.insert(k.to_owned(), v);
        };
        put("task", self.task.clone());
        put("operator", self.operator.clone());
        put("board_dictionary", self.board.dictionary.clone());
        put("board_squares_x", self.board.squares_x.to_string());
        put("board_squares_y", self.board.squares_y.to_string());
        put("board_square_m", self.board.square_m.to_string());
        put("board_marker_m", self.board.marker_m.to_string());
        put(
            "finger_marker_ids",
            format!(
                "{},{}",
                self.finger_marker_ids[0], self.finger_marker_ids[1]
            ),
        );
        put("finger_marker_m", self.finger_marker_m.to_string());
        put("gripper_open_m", self.gripper_open_m.to_string());
        put("gripper_closed_m", self.gripper_closed_m.to_string());
        put("rig", self.rig.clone());
        map
    }

    /// The gripper aperture in `[0, 1]` for a fingertip distance, m, by the session's linear
    /// open/closed calibration (clamped).
    pub fn aperture(&self, finger_distance_m: f64) -> f64 {
        ((finger_distance_m - self.gripper_closed_m)
            / (self.gripper_open_m - self.gripper_closed_m))
            .clamp(0.0, 1.0)
    }

    /// The fingertip distance, m, that gives an aperture in `[0, 1]` (inverse of
    /// [`aperture`](Self::aperture)).
    pub fn finger_distance_m(&self, aperture: f64) -> f64 {
        self.gripper_closed_m
            + aperture.clamp(0.0, 1.0) * (self.gripper_open_m - self.gripper_closed_m)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The fixtures' metadata record.
    pub(crate) fn fixture_record() -> BTreeMap<String, String> {
        [
            ("task", "tea_bag_placement"),
            ("operator", "synthetic"),
            ("board_dictionary", "DICT_4X4_50"),
            ("board_squares_x", "5"),
            ("board_squares_y", "7"),
            ("board_square_m", "0.1"),
            ("board_marker_m", "0.075"),
            ("finger_marker_ids", "40,41"),
            ("finger_marker_m", "0.016"),
            ("gripper_open_m", "0.1"),
            ("gripper_closed_m", "0.03"),
            ("rig", "mobile-umi/1"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
    }

    #[test]
    fn parses_and_round_trips_the_fixture_record() {
        let meta = SessionMeta::from_record(&fixture_record(), Path::new("a.mcap")).unwrap();
        assert_eq!(meta.board.squares_y, 7);
        assert_eq!(meta.finger_marker_ids, [40, 41]);
        assert!((meta.aperture(0.0965) - 0.95).abs() < 1e-12);
        assert_eq!(meta.aperture(0.2), 1.0);
        assert_eq!(meta.aperture(0.0), 0.0);
        assert!((meta.finger_distance_m(0.95) - 0.0965).abs() < 1e-12);
        let again = SessionMeta::from_record(&meta.to_record(), Path::new("a.mcap")).unwrap();
        assert_eq!(again, meta);
    }

    #[test]
    fn names_the_bad_field_and_file() {
        let mut rec = fixture_record();
        rec.remove("board_square_m");
        let err = SessionMeta::from_record(&rec, Path::new("x/s.mcap"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("board_square_m") && err.contains("missing") && err.contains("x/s.mcap"),
            "{err}"
        );
        let mut rec = fixture_record();
        rec.insert("finger_marker_ids".into(), "40".into());
        let err = SessionMeta::from_record(&rec, Path::new("s.mcap"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("finger_marker_ids"), "{err}");
        let mut rec = fixture_record();
        rec.insert("gripper_open_m".into(), "0.01".into());
        assert!(SessionMeta::from_record(&rec, Path::new("s.mcap")).is_err());
    }
}
