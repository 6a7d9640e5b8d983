//! `mumi ingest`: sources → sessions → processing in parallel → catalog, one atomic commit per
//! batch of sessions. A session that cannot be read or fails the gate is stored rejected with
//! its reasons; the others land in the same run.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use indicatif::ProgressBar;
use mumi_catalog::{At, Catalog, FrameImages, FrameRecord, SessionBatch, SessionRecord, now_ms};
use mumi_kinematics::quat_to_wxyz;
use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::config::IngestConfig;
use crate::process::{INGEST_VERSION, Processed, process};
use crate::shard::Shard;
use mumi_session::{
    Error as SessionError, ImageBytes, ImageFrame, ImageReader, find_sessions, read_recording_with,
    session_id, session_id_of,
};

/// Sessions per catalog commit. Default 8.
pub const BATCH_SESSIONS: usize = 8;

/// What an ingest run did.
#[derive(Debug, Default)]
pub struct IngestSummary {
    /// Sessions found under the sources.
    pub found: usize,
    /// Sessions already in the catalog (same content hash), skipped.
    pub skipped: Vec<PathBuf>,
    /// Sessions found that belong to other shards (`--shard`), left to their workers.
    pub other_shards: usize,
    /// Sessions written, with their verdicts.
    pub written: Vec<Processed>,
    /// Sources that hold no session, and entries under them that could not be read, with
    /// the reason.
    pub not_sessions: Vec<SessionError>,
    /// What a writer that died before left in the catalog, cleared before this ingest wrote.
    pub recovered: mumi_catalog::Recovered,
    /// The catalog commits this run made, their retries and its writer-lock waits.
    pub commits: mumi_catalog::CommitStats,
}

fn stored(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = quat_to_wxyz(&p.rotation);
    [t.x, t.y, t.z, q[0], q[1], q[2], q[3]]
}

/// The JPEGs of a processed session's frames that stayed in its files, read a row group
/// at a time as the catalog writes them.
#[derive(Debug)]
struct SessionImages {
    reader: Arc<ImageReader>,
    /// Per frame: the chest and hand image (their places; bytes only for images a read kept).
    images: Vec<[ImageFrame; 2]>,
}

impl FrameImages for SessionImages {
    fn load(&self, range: Range<usize>) -> std::result::Result<Vec<[Vec<u8>; 2]>, String> {
        let frames = self.images.get(range.clone()).ok_or_else(|| {
            format!(
                "frames {range:?} asked of a session of {} frames",
                self.images.len()
            )
        })?;
        let pairs: Vec<[&ImageFrame; 2]> = frames.iter().map(|[c, h]| [c, h]).collect();
        self.reader.read_pairs(&pairs).map_err(|e| e.to_string())
    }
}

/// A processed session as catalog rows (consumes the frames' JPEG bytes; those that stayed
/// in the session's files are read as the frames are written); `cfg`'s quality limits are
/// stored with the verdict they gave.
pub fn to_batch(p: &mut Processed, ingest_id: &str, cfg: &IngestConfig) -> SessionBatch {
    let session = SessionRecord {
        session_id: p.session_id.clone(),
        source: p.source.display().to_string(),
        task: p.task.clone(),
        operator: p.operator.clone(),
        accepted: p.accepted(),
        reject_reasons: p.reject_reasons.clone(),
        quality: p.quality.clone(),
        gripper_calibration_m: p.gripper_calibration_m,
        ingest_version: INGEST_VERSION.into(),
        ingest_id: ingest_id.into(),
        ingested_at_ms: now_ms(),
        task_segment_ns: p.task_segment_ns,
        scene: p.scene.clone(),
        grid_period_ns: p.grid_period_ns,
        quality_limits: Some(cfg.quality.limits_by_column()),
        focal_length_px: match &p.intrinsics {
            [Some(chest), Some(hand)] => Some([chest.fx, hand.fx]),
            _ => None,
        },
    };
    let frames = p
        .frames
        .iter_mut()
        .map(|f| FrameRecord {
            frame_index: f.frame_index as i32,
            t_ns: f.t_ns,
            chest: stored(&f.chest),
            hand: stored(&f.hand),
            rel: stored(&f.rel),
            base: [f.base.x_m, f.base.y_m, f.base.yaw_rad],
            gripper: f.gripper,
            chest_jpeg: std::mem::take(&mut f.chest_image.data),
            hand_jpeg: std::mem::take(&mut f.hand_image.data),
            chest_image_dt_ms: f.chest_image_dt_ms,
            hand_image_dt_ms: f.hand_image_dt_ms,
        })
        .collect();
    // A reader is there only when images stayed in the files (`Processed::images`).
    let images = p.images.clone().map(|reader| {
        Arc::new(SessionImages {
            reader,
            images: p
                .frames
                .iter()
                .map(|f| [f.chest_image.clone(), f.hand_image.clone()])
                .collect(),
        }) as Arc<dyn FrameImages>
    });
    SessionBatch {
        session,
        frames,
        images,
    }
}

/// The id a session is stored under: its content hash, or for a path whose files cannot be
/// read, a hash of the path, so its rejection lands too.
fn stored_id(path: &Path) -> String {
    session_id_of(path).unwrap_or_else(|_| {
        session_id(
            blake3::hash(path.display().to_string().as_bytes())
                .to_hex()
                .as_str(),
        )
    })
}

/// Reads and processes one session; a session that cannot be read becomes a rejected one.
pub fn ingest_one(path: &Path, cfg: &IngestConfig) -> Processed {
    // The images stay in the file until a stage reads the few it needs.
    match read_recording_with(path, &cfg.topics, ImageBytes::InFile) {
        Ok(rec) => process(rec, cfg),
        Err(e) => {
            let id = stored_id(path);
            let reason = match &e {
                SessionError::NotMcap { .. } => "not_mcap".to_string(),
                SessionError::Rosbag2 { .. } => "bad_rosbag2_metadata".to_string(),
                other => format!("unreadable:{other}"),
            };
            Processed::unreadable(path, id, reason)
        }
    }
}

/// Ingests every session under `sources` that `shard` owns into the catalog, after clearing
/// what a crashed writer left ([`Catalog::recover`]). `progress` counts sessions;
/// `observe` sees each processed session (frames with their images) before it is written,
/// e.g. to record it for the viewer; `committed` sees each session once its batch has
/// committed, as it lands (a verdict line per session while the rest are still processed).
pub fn ingest(
    sources: &[PathBuf],
    shard: Shard,
    cfg: &IngestConfig,
    catalog: &Catalog,
    progress: &ProgressBar,
    observe: &mut dyn FnMut(&Processed),
    committed: &mut dyn FnMut(&Processed),
) -> std::result::Result<IngestSummary, mumi_catalog::Error> {
    let mut summary = IngestSummary {
        recovered: catalog.recover()?,
        ..IngestSummary::default()
    };
    let mut paths = Vec::new();
    for source in sources {
        match find_sessions(source) {
            Ok(found) => {
                paths.extend(found.sessions);
                summary.not_sessions.extend(found.skipped);
            }
            Err(e) => summary.not_sessions.push(e),
        }
    }
    paths.sort();
    paths.dedup();
    summary.found = paths.len();
    let known = catalog.session_ids(&At::Latest)?;
    let ids: Vec<String> = paths.par_iter().map(|p| stored_id(p)).collect();
    let mut todo = Vec::new();
    for (path, id) in paths.into_iter().zip(ids) {
        if !shard.owns(&id) {
            summary.other_shards += 1;
        } else if known.contains(&id) {
            summary.skipped.push(path);
        } else {
            todo.push(path);
        }
    }
    progress.set_length(todo.len() as u64);
    let ingest_id = format!("{:x}-{}", now_ms(), std::process::id());
    for chunk in todo.chunks(BATCH_SESSIONS) {
        let mut processed: Vec<Processed> = chunk
            .par_iter()
            .map(|p| {
                let out = ingest_one(p, cfg);
                progress.inc(1);
                out
            })
            .collect();
        for p in &processed {
            observe(p);
        }
        let batches: Vec<SessionBatch> = processed
            .iter_mut()
            .map(|p| to_batch(p, &ingest_id, cfg))
            .collect();
        let outcome = catalog.append(&batches)?;
        summary.commits.add(&outcome.stats);
        for p in processed {
            if outcome.added.contains(&p.session_id) {
                tracing::info!(
                    session = %p.session_id,
                    accepted = p.accepted(),
                    frames = p.frames.len(),
                    source = %p.source.display(),
                    "ingested"
                );
                committed(&p);
                summary.written.push(p);
            } else {
                summary.skipped.push(p.source.clone());
            }
        }
    }
    Ok(summary)
}
