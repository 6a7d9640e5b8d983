//! Typed reads: the tables' rows back as the records that were written, so that no crate
//! but this one names a column. One null policy for every table: a null in a nullable float
//! column reads as NaN (NaN is what was written as null), in a nullable integer or string
//! column as `None`; a null where the schema allows none is an error naming the table, the
//! column and the row. Columns a table gained after a catalog was written (the sessions'
//! task segment, scene, grid period and quality limits) read as `None` from an older
//! catalog.

use std::collections::BTreeMap;

use crate::catalog::{At, Catalog, Version};
use crate::quality::Quality;
use crate::records::{
    FrameRecord, LabelRecord, LabelSet, LabelSetHeader, LabelSetInfo, SessionRecord,
};
use crate::schema::{label_sets_spec, labels_spec};
use crate::{DataFrame, Error, Result};
use polars::prelude::{IntoLazy, col, lit};

/// A frame's columns, read with the table's name for errors.
pub(crate) struct Columns<'a> {
    df: &'a DataFrame,
    table: &'static str,
}

impl<'a> Columns<'a> {
    pub(crate) fn new(df: &'a DataFrame, table: &'static str) -> Self {
        Self { df, table }
    }

    fn err(&self, column: &str, reason: String) -> Error {
        Error::Schema {
            table: self.table,
            column: leak(column),
            reason,
        }
    }

    fn column(&self, name: &str) -> Result<&'a crate::Column> {
        self.df
            .column(name)
            .map_err(|e| self.err(name, e.to_string()))
    }

    /// Values that must be there: a null is an error naming its row.
    fn required<T>(&self, name: &str, values: impl Iterator<Item = Option<T>>) -> Result<Vec<T>> {
        values
            .enumerate()
            .map(|(row, v)| v.ok_or_else(|| self.err(name, format!("row {row} is null"))))
            .collect()
    }

    pub(crate) fn strs(&self, name: &str) -> Result<Vec<String>> {
        let c = self.column(name)?;
        let ca = c.str().map_err(|e| self.err(name, e.to_string()))?;
        self.required(name, ca.iter().map(|v| v.map(str::to_owned)))
    }

    /// Optional strings; a column the table does not have reads as all `None`.
    pub(crate) fn opt_strs(&self, name: &str) -> Result<Vec<Option<String>>> {
        let Ok(c) = self.df.column(name) else {
            return Ok(vec![None; self.df.height()]);
        };
        let ca = c.str().map_err(|e| self.err(name, e.to_string()))?;
        Ok(ca.iter().map(|v| v.map(str::to_owned)).collect())
    }

    fn i64s(&self, name: &str) -> Result<Vec<i64>> {
        let c = self.column(name)?;
        let ca = c.i64().map_err(|e| self.err(name, e.to_string()))?;
        self.required(name, ca.iter())
    }

    /// Optional integers; a column the table does not have reads as all `None`.
    fn opt_i64s(&self, name: &str) -> Result<Vec<Option<i64>>> {
        let Ok(c) = self.df.column(name) else {
            return Ok(vec![None; self.df.height()]);
        };
        let ca = c.i64().map_err(|e| self.err(name, e.to_string()))?;
        Ok(ca.iter().collect())
    }

    fn i32s(&self, name: &str) -> Result<Vec<i32>> {
        let c = self.column(name)?;
        let ca = c.i32().map_err(|e| self.err(name, e.to_string()))?;
        self.required(name, ca.iter())
    }

    /// Floats, null as NaN.
    fn f64s(&self, name: &str) -> Result<Vec<f64>> {
        let c = self.column(name)?;
        let ca = c.f64().map_err(|e| self.err(name, e.to_string()))?;
        Ok(ca.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
    }

    /// Optional floats; a column the table does not have, and a null, read as `None`.
    fn opt_f64s(&self, name: &str) -> Result<Vec<Option<f64>>> {
        let Ok(c) = self.df.column(name) else {
            return Ok(vec![None; self.df.height()]);
        };
        let ca = c.f64().map_err(|e| self.err(name, e.to_string()))?;
        Ok(ca.iter().collect())
    }

    fn bools(&self, name: &str) -> Result<Vec<bool>> {
        let c = self.column(name)?;
        let ca = c.bool().map_err(|e| self.err(name, e.to_string()))?;
        self.required(name, ca.iter())
    }

    fn bins(&self, name: &str) -> Result<Vec<Vec<u8>>> {
        let c = self.column(name)?;
        let ca = c.binary().map_err(|e| self.err(name, e.to_string()))?;
        self.required(name, ca.iter().map(|v| v.map(<[u8]>::to_vec)))
    }

    /// Lists of strings (a null list is an error; a null string in one is dropped).
    fn str_lists(&self, name: &str) -> Result<Vec<Vec<String>>> {
        let c = self.column(name)?;
        let list = c.list().map_err(|e| self.err(name, e.to_string()))?;
        (0..list.len())
            .map(|row| {
                let s = list
                    .get_as_series(row)
                    .ok_or_else(|| self.err(name, format!("row {row} is null")))?;
                let ca = s.str().map_err(|e| self.err(name, e.to_string()))?;
                Ok(ca.iter().flatten().map(str::to_owned).collect())
            })
            .collect()
    }

    /// Lists of floats (a null list is an error; a null float in one reads as NaN).
    fn f64_lists(&self, name: &str) -> Result<Vec<Vec<f64>>> {
        let c = self.column(name)?;
        let list = c.list().map_err(|e| self.err(name, e.to_string()))?;
        (0..list.len())
            .map(|row| {
                let s = list
                    .get_as_series(row)
                    .ok_or_else(|| self.err(name, format!("row {row} is null")))?;
                let ca = s.f64().map_err(|e| self.err(name, e.to_string()))?;
                Ok(ca.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
            })
            .collect()
    }

    /// The seven columns `{prefix}_{x,y,z,qw,qx,qy,qz}` as stored poses.
    fn poses(&self, prefix: &str) -> Result<Vec<[f64; 7]>> {
        let cols: Vec<Vec<f64>> = ["x", "y", "z", "qw", "qx", "qy", "qz"]
            .iter()
            .map(|c| self.f64s(&format!("{prefix}_{c}")))
            .collect::<Result<_>>()?;
        Ok((0..self.df.height())
            .map(|i| std::array::from_fn(|k| cols[k][i]))
            .collect())
    }

    /// Numbers of an integer or float column as floats, null (or a column the table does
    /// not have) as NaN.
    fn numbers(&self, name: &str) -> Result<Vec<f64>> {
        let Ok(c) = self.df.column(name) else {
            return Ok(vec![f64::NAN; self.df.height()]);
        };
        let c = c
            .cast(&polars::prelude::DataType::Float64)
            .map_err(|e| self.err(name, e.to_string()))?;
        let ca = c.f64().map_err(|e| self.err(name, e.to_string()))?;
        Ok(ca.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
    }
}

/// Column names in errors are `&'static str` (the schema's); a name built at run time is
/// leaked once, which only happens on an error path.
fn leak(name: &str) -> &'static str {
    use crate::schema::{frames_spec, labels_spec, sessions_spec};
    [sessions_spec(), frames_spec(), labels_spec()]
        .iter()
        .flat_map(|spec| spec.names())
        .find(|n| *n == name)
        .unwrap_or_else(|| Box::leak(name.to_owned().into_boxed_str()))
}

/// The `sessions` rows of a frame, in its order.
fn session_records(df: &DataFrame) -> Result<Vec<SessionRecord>> {
    if df.height() == 0 {
        return Ok(Vec::new());
    }
    let c = Columns::new(df, "sessions");
    let (ids, sources, tasks, operators) = (
        c.strs("session_id")?,
        c.strs("source")?,
        c.strs("task")?,
        c.strs("operator")?,
    );
    let (accepted, reasons) = (c.bools("accepted")?, c.str_lists("reject_reasons")?);
    let quality = crate::quality::quality_columns()
        .into_iter()
        .map(|(name, m, n)| Ok((m, n, c.numbers(&name)?)))
        .collect::<Result<Vec<_>>>()?;
    let (open, closed) = (c.f64s("gripper_open_m")?, c.f64s("gripper_closed_m")?);
    let (version, ingest_id, at_ms) = (
        c.strs("ingest_version")?,
        c.strs("ingest_id")?,
        c.i64s("ingested_at_ms")?,
    );
    let (start, end, scene, period) = (
        c.opt_i64s("task_start_ns")?,
        c.opt_i64s("task_end_ns")?,
        c.opt_strs("scene")?,
        c.opt_i64s("grid_period_ns")?,
    );
    let limits = c
        .opt_strs("quality_limits")?
        .into_iter()
        .map(|json| {
            json.map(|j| {
                serde_json::from_str::<BTreeMap<String, f64>>(&j).map_err(|e| Error::Schema {
                    table: "sessions",
                    column: "quality_limits",
                    reason: format!("not a JSON object of numbers: {e}"),
                })
            })
            .transpose()
        })
        .collect::<Result<Vec<_>>>()?;
    let (chest_fx, hand_fx) = (c.opt_f64s("chest_fx_px")?, c.opt_f64s("hand_fx_px")?);
    Ok((0..df.height())
        .map(|i| SessionRecord {
            session_id: ids[i].clone(),
            source: sources[i].clone(),
            task: tasks[i].clone(),
            operator: operators[i].clone(),
            accepted: accepted[i],
            reject_reasons: reasons[i].clone(),
            quality: {
                let mut q = Quality::default();
                for (m, n, values) in &quality {
                    match n {
                        Some(n) => q.set_node(*m, *n, values[i]),
                        None => q.set(*m, values[i]),
                    }
                }
                q
            },
            gripper_calibration_m: [open[i], closed[i]],
            ingest_version: version[i].clone(),
            ingest_id: ingest_id[i].clone(),
            ingested_at_ms: at_ms[i],
            task_segment_ns: start[i].zip(end[i]).map(|(a, b)| [a, b]),
            scene: scene[i].clone(),
            grid_period_ns: period[i],
            quality_limits: limits[i].clone(),
            focal_length_px: chest_fx[i].zip(hand_fx[i]).map(|(c, h)| [c, h]),
        })
        .collect())
}

/// The `frames` rows of a frame, in its order; the JPEGs empty when the frame has none.
fn frame_records(df: &DataFrame) -> Result<Vec<FrameRecord>> {
    if df.height() == 0 {
        return Ok(Vec::new());
    }
    let c = Columns::new(df, "frames");
    let images = |name: &str| -> Result<Vec<Vec<u8>>> {
        if df.column(name).is_ok() {
            c.bins(name)
        } else {
            Ok(vec![Vec::new(); df.height()])
        }
    };
    let (index, t) = (c.i32s("frame_index")?, c.i64s("t_ns")?);
    let (chest, hand, rel) = (c.poses("chest")?, c.poses("hand")?, c.poses("rel")?);
    let base = [c.f64s("base_x")?, c.f64s("base_y")?, c.f64s("base_yaw")?];
    let gripper = c.f64s("gripper")?;
    let (chest_jpeg, hand_jpeg) = (images("chest_jpeg")?, images("hand_jpeg")?);
    let (chest_dt, hand_dt) = (c.f64s("chest_image_dt_ms")?, c.f64s("hand_image_dt_ms")?);
    let mut chest_jpeg = chest_jpeg.into_iter();
    let mut hand_jpeg = hand_jpeg.into_iter();
    Ok((0..df.height())
        .map(|i| FrameRecord {
            frame_index: index[i],
            t_ns: t[i],
            chest: chest[i],
            hand: hand[i],
            rel: rel[i],
            base: [base[0][i], base[1][i], base[2][i]],
            gripper: gripper[i],
            chest_jpeg: chest_jpeg.next().unwrap_or_default(),
            hand_jpeg: hand_jpeg.next().unwrap_or_default(),
            chest_image_dt_ms: chest_dt[i],
            hand_image_dt_ms: hand_dt[i],
        })
        .collect())
}

/// The rows of `label_sets`, one per set name (the first committed wins: a name is checked
/// under the labels writer lock, so a second row of one name is never written).
fn label_set_infos(df: &DataFrame) -> Result<Vec<LabelSetInfo>> {
    if df.height() == 0 {
        return Ok(Vec::new());
    }
    let c = Columns::new(df, "label_sets");
    let (names, builds, variants, snapshots) = (
        c.strs("label_set")?,
        c.strs("build_id")?,
        c.strs("variant")?,
        c.strs("snapshot")?,
    );
    let (sv, fv) = (
        c.i64s("snapshot_sessions_version")?,
        c.i64s("snapshot_frames_version")?,
    );
    let (labeling, stats) = (c.strs("labeling_version")?, c.strs("stats")?);
    let (state_names, action_names) = (c.str_lists("state_names")?, c.str_lists("action_names")?);
    let (sessions, frames, valid, created) = (
        c.i64s("sessions")?,
        c.i64s("frames")?,
        c.i64s("valid_frames")?,
        c.i64s("created_at_ms")?,
    );
    let mut out: Vec<LabelSetInfo> = Vec::with_capacity(df.height());
    let mut state_names = state_names.into_iter();
    let mut action_names = action_names.into_iter();
    for i in 0..df.height() {
        let (sn, an) = (
            state_names.next().unwrap_or_default(),
            action_names.next().unwrap_or_default(),
        );
        if out.iter().any(|o| o.header.name == names[i]) {
            continue;
        }
        out.push(LabelSetInfo {
            header: LabelSetHeader {
                name: names[i].clone(),
                variant: variants[i].clone(),
                snapshot: snapshots[i].clone(),
                snapshot_sessions_version: sv[i],
                snapshot_frames_version: fv[i],
                stats_json: stats[i].clone(),
                labeling_version: labeling[i].clone(),
                state_names: sn,
                action_names: an,
            },
            build_id: Some(builds[i].clone()),
            sessions: sessions[i].max(0) as usize,
            frames: frames[i].max(0) as usize,
            valid_frames: valid[i].max(0) as usize,
            created_at_ms: Some(created[i]),
        });
    }
    Ok(out)
}

/// One label set's rows of a frame (already filtered to the set and sorted), with `header`
/// (its `label_sets` row), or else the header its first row carries (a set written before
/// `label_sets` existed).
fn label_set(df: &DataFrame, name: &str, header: Option<LabelSetHeader>) -> Result<LabelSet> {
    let c = Columns::new(df, "labels");
    let (ids, index, t) = (
        c.strs("session_id")?,
        c.i32s("frame_index")?,
        c.i64s("t_ns")?,
    );
    let (states, deltas, actions, valid) = (
        c.f64_lists("state")?,
        c.f64_lists("delta_state")?,
        c.f64_lists("action")?,
        c.bools("valid")?,
    );
    let header = match header {
        Some(h) => h,
        None => {
            // The set-level columns repeat on every row: the first row's value is the set's.
            let no_rows = |column: &str| c.err(column, format!("label set {name:?} has no rows"));
            let first = |column: &str| -> Result<String> {
                let ca = c
                    .column(column)?
                    .str()
                    .map_err(|e| c.err(column, e.to_string()))?;
                ca.get(0).map(str::to_owned).ok_or_else(|| no_rows(column))
            };
            let first_i64 = |column: &str| -> Result<i64> {
                let ca = c
                    .column(column)?
                    .i64()
                    .map_err(|e| c.err(column, e.to_string()))?;
                ca.get(0).ok_or_else(|| no_rows(column))
            };
            LabelSetHeader {
                name: name.to_owned(),
                variant: first("variant")?,
                snapshot: first("snapshot")?,
                snapshot_sessions_version: first_i64("snapshot_sessions_version")?,
                snapshot_frames_version: first_i64("snapshot_frames_version")?,
                stats_json: first("stats")?,
                labeling_version: first("labeling_version")?,
                state_names: Vec::new(),
                action_names: Vec::new(),
            }
        }
    };
    let mut states = states.into_iter();
    let mut deltas = deltas.into_iter();
    let mut actions = actions.into_iter();
    let rows = (0..df.height())
        .map(|i| LabelRecord {
            session_id: ids[i].clone(),
            frame_index: index[i],
            t_ns: t[i],
            state: states.next().unwrap_or_default(),
            delta_state: deltas.next().unwrap_or_default(),
            action: actions.next().unwrap_or_default(),
            valid: valid[i],
        })
        .collect();
    Ok(LabelSet { header, rows })
}

/// Where a label set's rows are: its build, or the rows written before `label_sets` existed.
enum Rows {
    Build(Box<LabelSetInfo>),
    Legacy,
}

impl Catalog {
    /// The sets `label_sets` lists at `lsv`, and the names of those whose rows in `labels`
    /// at `lv` predate it (a null `build_id`), each sorted.
    fn label_set_index(
        &self,
        lv: Option<Version>,
        lsv: Option<Version>,
    ) -> Result<(Vec<LabelSetInfo>, Vec<String>)> {
        let built =
            label_set_infos(&self.read_table("label_sets", &label_sets_spec(), lsv, None)?)?;
        let df = self.read_table(
            "labels",
            &labels_spec(),
            lv,
            Some(&["label_set", "build_id"]),
        )?;
        let mut legacy = Vec::new();
        if df.height() > 0 {
            let c = Columns::new(&df, "labels");
            for (name, build) in c
                .strs("label_set")?
                .into_iter()
                .zip(c.opt_strs("build_id")?)
            {
                if build.is_none() && !built.iter().any(|b| b.header.name == name) {
                    legacy.push(name);
                }
            }
        }
        legacy.sort();
        legacy.dedup();
        let mut built = built;
        built.sort_by(|a, b| a.header.name.cmp(&b.header.name));
        Ok((built, legacy))
    }

    /// Where label set `name`'s rows are as of `at`; an error naming it when it does not
    /// resolve there.
    fn label_set_rows(&self, at: &At, name: &str) -> Result<(Option<Version>, Rows)> {
        let (lv, lsv) = self.resolve_labels(at)?;
        let (built, legacy) = self.label_set_index(lv, lsv)?;
        if let Some(info) = built.into_iter().find(|b| b.header.name == name) {
            return Ok((lv, Rows::Build(Box::new(info))));
        }
        if legacy.iter().any(|l| l == name) {
            return Ok((lv, Rows::Legacy));
        }
        if let At::Snapshot(snapshot) = at
            && self.label_sets(&At::Latest)?.iter().any(|s| s == name)
        {
            let mut pinned_by = Vec::new();
            for s in self.snapshots()? {
                let at = At::Snapshot(s.name.clone());
                if self.label_sets(&at)?.iter().any(|n| n == name) {
                    pinned_by.push(s.name);
                }
            }
            return Err(Error::LabelSetAfterSnapshot {
                name: name.into(),
                snapshot: snapshot.clone(),
                pinned_by,
            });
        }
        Err(Error::NoLabelSet {
            name: name.into(),
            path: self.root().join("labels"),
        })
    }

    /// The label sets as of `at`, sorted.
    pub fn label_sets(&self, at: &At) -> Result<Vec<String>> {
        let (lv, lsv) = self.resolve_labels(at)?;
        let (built, legacy) = self.label_set_index(lv, lsv)?;
        let mut names: Vec<String> = built.into_iter().map(|b| b.header.name).collect();
        names.extend(legacy);
        names.sort();
        Ok(names)
    }

    /// Every label set as of `at`, sorted by name, without reading the rows of those
    /// `label_sets` lists (a set written before it existed is counted from its rows).
    pub fn label_set_infos(&self, at: &At) -> Result<Vec<LabelSetInfo>> {
        let (lv, lsv) = self.resolve_labels(at)?;
        let (mut out, legacy) = self.label_set_index(lv, lsv)?;
        for name in legacy {
            let df = self.label_rows(lv, &name, &Rows::Legacy)?;
            out.push(label_set(&df, &name, None)?.info());
        }
        out.sort_by(|a, b| a.header.name.cmp(&b.header.name));
        Ok(out)
    }

    /// One label set's rows as of `at`, ordered by session and frame; an error naming the
    /// set when it does not resolve there. Rows of a build that never committed its
    /// `label_sets` row are not among them.
    pub fn labels(&self, at: &At, label_set: &str) -> Result<DataFrame> {
        let (lv, rows) = self.label_set_rows(at, label_set)?;
        self.label_rows(lv, label_set, &rows)
    }

    fn label_rows(&self, lv: Option<Version>, name: &str, rows: &Rows) -> Result<DataFrame> {
        let only = Some(("label_set", name));
        let df = self.read_partition("labels", &labels_spec(), lv, None, only)?;
        let pe = |source| Error::Polars {
            source,
            path: self.root().join("labels"),
        };
        let build = match rows {
            Rows::Build(info) => col("build_id").eq(lit(info.build_id.clone().unwrap_or_default())),
            Rows::Legacy => col("build_id").is_null(),
        };
        df.lazy()
            .filter(col("label_set").eq(lit(name.to_owned())).and(build))
            .sort(["session_id", "frame_index"], Default::default())
            .collect()
            .map_err(pe)
    }

    /// The `sessions` rows as of `at`, one per session id (the first written wins), in the
    /// table's order.
    pub fn session_records(&self, at: &At) -> Result<Vec<SessionRecord>> {
        session_records(&self.sessions(at)?)
    }

    /// One session's frames as of `at`, in frame order, with their JPEGs when `with_images`
    /// (else the JPEG fields are empty).
    pub fn frame_records(
        &self,
        at: &At,
        session_id: &str,
        with_images: bool,
    ) -> Result<Vec<FrameRecord>> {
        frame_records(&self.frames(at, Some(session_id), with_images)?)
    }

    /// Label set `name` as of `at`: its header and its rows ordered by session and frame; an
    /// error naming the set when it does not resolve there.
    pub fn label_set(&self, at: &At, name: &str) -> Result<LabelSet> {
        let (lv, rows) = self.label_set_rows(at, name)?;
        let df = self.label_rows(lv, name, &rows)?;
        let header = match rows {
            Rows::Build(info) => Some(info.header),
            Rows::Legacy => None,
        };
        label_set(&df, name, header)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Column, DataFrame};

    /// A null in a required column names the table, the column and the row; in a nullable
    /// float it is NaN; a column a table gained later reads as `None`.
    #[test]
    fn one_null_policy() {
        let df = DataFrame::new_infer_height(vec![
            Column::new("t_ns".into(), [Some(1i64), None]),
            Column::new("gripper".into(), [Some(0.5f64), None]),
        ])
        .unwrap();
        let c = Columns::new(&df, "frames");
        let err = c.i64s("t_ns").unwrap_err().to_string();
        assert!(
            err.contains("frames") && err.contains("t_ns") && err.contains("row 1"),
            "{err}"
        );
        let g = c.f64s("gripper").unwrap();
        assert_eq!(g[0], 0.5);
        assert!(g[1].is_nan());
        assert_eq!(c.opt_i64s("task_start_ns").unwrap(), [None, None]);
        assert!(c.f64s("nope").unwrap_err().to_string().contains("nope"));
    }
}
