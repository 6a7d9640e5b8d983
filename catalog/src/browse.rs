//! What a person browsing the catalog asks of it: the sessions, filtered, as a listing; one
//! session found by a prefix of its id; that session's row, a summary of its frames and its
//! first frames. Column names stay in this crate: callers print the frames they get.

use polars::prelude::*;

use crate::catalog::{At, Catalog};
use crate::{Error, Result};

/// Which sessions a listing keeps. Default: all.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SessionFilter {
    /// Only the accepted ones.
    pub accepted: bool,
    /// Only the rejected ones.
    pub rejected: bool,
    /// Only those of this task.
    pub task: Option<String>,
}

/// One session as `mumi catalog show` presents it.
#[derive(Debug, Clone)]
pub struct SessionOverview {
    /// The session's id.
    pub session_id: String,
    /// Its `sessions` row: identity, metrics, verdict (one row).
    pub row: DataFrame,
    /// Its frames in one row: count, first and last stamp (ns), gripper range, the largest
    /// chest-image and smallest hand-image offsets from the grid (ms).
    pub summary: DataFrame,
    /// Its first `head` frames: index, stamp (ns), base pose (`W_c`, m and rad), the hand
    /// relative to the chest (`C_c`, m) and the gripper aperture.
    pub head: DataFrame,
}

impl Catalog {
    /// The sessions as of `at` that `filter` keeps, one row each (id, task, verdict, length
    /// in s, frames, reasons, source), sorted by task and source.
    pub fn list_sessions(&self, at: &At, filter: &SessionFilter) -> Result<DataFrame> {
        let df = self.sessions(at)?;
        if df.height() == 0 {
            return Ok(df);
        }
        let mut lf = df.lazy();
        if filter.accepted {
            lf = lf.filter(col("accepted"));
        }
        if filter.rejected {
            lf = lf.filter(col("accepted").not());
        }
        if let Some(t) = &filter.task {
            lf = lf.filter(col("task").eq(lit(t.clone())));
        }
        lf.select([
            col("session_id"),
            col("task"),
            col("accepted"),
            col("duration_s"),
            col("n_frames"),
            col("reject_reasons"),
            col("source"),
        ])
        .sort(["task", "source"], Default::default())
        .collect()
        .map_err(|source| self.polars_error("sessions", source))
    }

    /// The one session id as of `at` that is `prefix` or starts with it; none, or several,
    /// is an error naming the prefix (and the matches).
    pub fn find_session(&self, at: &At, prefix: &str) -> Result<String> {
        let mut matches: Vec<String> = self
            .session_ids(at)?
            .into_iter()
            .filter(|id| id.starts_with(prefix))
            .collect();
        matches.sort();
        match matches.len() {
            1 => Ok(matches.remove(0)),
            0 => Err(Error::NoSession {
                prefix: prefix.into(),
                path: self.root().to_path_buf(),
            }),
            _ => Err(Error::AmbiguousSession {
                prefix: prefix.into(),
                matches,
            }),
        }
    }

    /// The session `prefix` names as of `at` (see [`Catalog::find_session`]), with a summary
    /// of its frames and its first `head` frames.
    pub fn session_overview(&self, at: &At, prefix: &str, head: usize) -> Result<SessionOverview> {
        let id = self.find_session(at, prefix)?;
        let pe = |table: &'static str| move |source| self.polars_error(table, source);
        let row = self
            .sessions(at)?
            .lazy()
            .filter(col("session_id").eq(lit(id.clone())))
            .collect()
            .map_err(pe("sessions"))?;
        let frames = self.frames(at, Some(&id), false)?;
        let summary = frames
            .clone()
            .lazy()
            .select([
                col("frame_index").count().alias("frames"),
                col("t_ns").min().alias("t_first_ns"),
                col("t_ns").max().alias("t_last_ns"),
                col("gripper").min().alias("gripper_min"),
                col("gripper").max().alias("gripper_max"),
                col("chest_image_dt_ms").max().alias("chest_dt_max_ms"),
                col("hand_image_dt_ms").min().alias("hand_dt_min_ms"),
            ])
            .collect()
            .map_err(pe("frames"))?;
        let head = frames
            .select([
                "frame_index",
                "t_ns",
                "base_x",
                "base_y",
                "base_yaw",
                "rel_x",
                "rel_y",
                "rel_z",
                "gripper",
            ])
            .map_err(pe("frames"))?
            .head(Some(head));
        Ok(SessionOverview {
            session_id: id,
            row,
            summary,
            head,
        })
    }

    fn polars_error(&self, table: &str, source: PolarsError) -> Error {
        Error::Polars {
            source,
            path: self.root().join(table),
        }
    }
}
