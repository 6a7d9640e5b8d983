//! The training data of one pinned snapshot and label set: every labelled frame's two images
//! (decoded in parallel once, resized to a square, cached on disk under a key of the
//! snapshot), its normalised state and history, and its normalised action chunk with the
//! validity mask. Sessions are split into training and validation by a seeded shuffle.
//!
//! Shapes: images `(frames, 3, size, size)` u8 RGB; states `(frames, 11)`; chunks
//! `(frames, horizon, 11)`; masks `(frames, horizon)`; all f32 but the images.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use mumi_catalog::{At, Catalog, TableVersions};
use mumi_labeling::{Action, DIM, SessionLabels, State, Stats, chunk};
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::error::Error;

/// Which snapshot and label set a run trains on, and what they resolved to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataSource {
    /// Catalog root.
    pub catalog: PathBuf,
    /// The pinned snapshot.
    pub snapshot: String,
    /// Its table versions.
    pub versions: TableVersions,
    /// The label set.
    pub label_set: String,
    /// Its hand frame (`chest` or `global`).
    pub variant: String,
    /// The snapshot the labels were built from.
    pub labels_from_snapshot: String,
    /// The labeling code that built them.
    pub labeling_version: String,
    /// The tasks of the labelled sessions, sorted (a run trained on one task deploys on it
    /// by default).
    #[serde(default)]
    pub tasks: Vec<String>,
    /// The cameras' resolution in the sessions, width × height px (what a simulated robot
    /// renders at to match).
    #[serde(default)]
    pub camera_px: Option<[u32; 2]>,
    /// The chest and hand cameras' horizontal focal lengths at `camera_px`'s width, px, in
    /// the first session (what a simulated robot renders with to see through the same
    /// lenses); `None` when the catalog does not have them, and in runs trained before
    /// they were recorded.
    #[serde(default)]
    pub focal_length_px: Option<[f64; 2]>,
    /// The labels' frame grid period, s: one action per period (`None` in runs trained
    /// before it was recorded).
    #[serde(default)]
    pub grid_period_s: Option<f64>,
}

/// The sessions of each split, by id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Training sessions.
    pub train: Vec<String>,
    /// Validation sessions (none when the snapshot has a single session).
    pub val: Vec<String>,
}

impl Split {
    /// Shuffles `sessions` with `seed` and holds out `round(n · fraction)` of them, at least
    /// one when there are two or more and `fraction > 0`; `fraction = 0` trains on all.
    pub fn by_session(sessions: &[String], fraction: f64, seed: u64) -> Self {
        let mut ids = sessions.to_vec();
        ids.sort();
        ids.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ SPLIT_SALT));
        let n = ids.len();
        let n_val = if n < 2 || fraction <= 0.0 {
            0
        } else {
            ((n as f64 * fraction).round() as usize).clamp(1, n - 1)
        };
        let val = {
            let mut v = ids[..n_val].to_vec();
            v.sort();
            v
        };
        let mut train = ids[n_val..].to_vec();
        train.sort();
        Self { train, val }
    }
}

/// Mixed into the split's seed so the split's stream differs from the weights'.
const SPLIT_SALT: u64 = 0x5eed_5017;

/// One session's frames inside a [`Dataset`].
#[derive(Debug, Clone)]
pub struct SessionSpan {
    /// Session id.
    pub id: String,
    /// First row in the dataset's tensors.
    pub start: usize,
    /// Rows.
    pub len: usize,
    /// Rows whose action is valid (the training samples), absolute indices.
    pub samples: Vec<usize>,
}

/// Every labelled frame of a snapshot's label set, ready for batches.
pub struct Dataset {
    /// Where it came from.
    pub source: DataSource,
    /// Normalisation statistics of the label set.
    pub stats: Stats,
    /// The sessions, in id order.
    pub sessions: Vec<SessionSpan>,
    /// Side of the stored square images, px.
    pub image_size: i64,
    /// Chest images, `(frames, 3, size, size)` u8.
    pub chest: Tensor,
    /// Hand images, `(frames, 3, size, size)` u8.
    pub hand: Tensor,
    /// Normalised `s_t`, `(frames, 11)`.
    pub state: Tensor,
    /// Normalised `Δs_{t-1}`, `(frames, 11)`.
    pub delta_state: Tensor,
    /// Normalised action chunks, `(frames, horizon, 11)`.
    pub chunks: Tensor,
    /// Chunk validity, `(frames, horizon)` f32 (1 valid).
    pub mask: Tensor,
    /// Raw (not normalised) states, for decoding chunks back to poses.
    pub raw_states: Vec<State>,
}

/// Progress of image decoding: `(done, total)` frames.
pub type DecodeProgress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// The 11-D rows of one labels column, each checked for its width.
fn fixed_rows<'a>(
    rows: impl Iterator<Item = &'a Vec<f64>>,
    column: &str,
    table: &Path,
) -> Result<Vec<[f64; DIM]>, Error> {
    rows.enumerate()
        .map(|(i, r)| {
            <[f64; DIM]>::try_from(r.as_slice()).map_err(|_| Error::Column {
                column: column.into(),
                path: table.to_path_buf(),
                reason: format!("row {i} has {} numbers, not {DIM}", r.len()),
            })
        })
        .collect()
}

/// Decodes a JPEG to RGB, resized to `size`², as CHW bytes.
pub fn decode_chw(jpeg: &[u8], size: i64) -> Result<Vec<u8>, String> {
    let cv = |e: opencv::Error| e.to_string();
    let buf = Mat::from_slice(jpeg).map_err(cv)?;
    let bgr = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_COLOR).map_err(cv)?;
    if bgr.empty() {
        return Err(format!("{} bytes do not decode as an image", jpeg.len()));
    }
    let mut small = Mat::default();
    opencv::imgproc::resize(
        &bgr,
        &mut small,
        Size::new(size as i32, size as i32),
        0.0,
        0.0,
        opencv::imgproc::INTER_AREA,
    )
    .map_err(cv)?;
    // BGR pixels → R, G, B planes, in OpenCV's kernels (a per-pixel loop here is the larger
    // part of the preprocessing in a debug build).
    let mut bgr_planes = opencv::core::Vector::<Mat>::new();
    opencv::core::split(&small, &mut bgr_planes).map_err(cv)?;
    let plane = (size * size) as usize;
    let mut chw = Vec::with_capacity(3 * plane);
    for c in [2, 1, 0] {
        let m = bgr_planes.get(c).map_err(cv)?;
        chw.extend_from_slice(m.data_bytes().map_err(cv)?);
    }
    Ok(chw)
}

const CACHE_MAGIC: &[u8; 8] = b"MUMIIMG1";

impl Dataset {
    /// Loads `label_set` as pinned by `snapshot`, with images resized to `image_size`² and
    /// chunks of `horizon`. Images come from `cache_dir` when it holds them for this snapshot,
    /// else they are decoded in parallel and stored there. Refuses a snapshot or a label set
    /// that does not resolve.
    pub fn load(
        catalog: &Catalog,
        snapshot: &str,
        label_set: &str,
        image_size: i64,
        horizon: usize,
        cache_dir: &Path,
        progress: DecodeProgress,
    ) -> Result<Self, Error> {
        let pinned = catalog.snapshot(snapshot)?;
        let at = At::Snapshot(snapshot.to_owned());
        let set = catalog.label_set(&at, label_set)?;
        let table = catalog.root().join("labels");
        let ids: Vec<String> = set.rows.iter().map(|r| r.session_id.clone()).collect();
        let frame_index: Vec<i32> = set.rows.iter().map(|r| r.frame_index).collect();
        let valid: Vec<bool> = set.rows.iter().map(|r| r.valid).collect();
        let states = fixed_rows(set.rows.iter().map(|r| &r.state), "state", &table)?;
        let deltas = fixed_rows(
            set.rows.iter().map(|r| &r.delta_state),
            "delta_state",
            &table,
        )?;
        let actions = fixed_rows(set.rows.iter().map(|r| &r.action), "action", &table)?;
        let stats: Stats =
            serde_json::from_str(&set.header.stats_json).map_err(|e| Error::Column {
                column: "stats".into(),
                path: table.clone(),
                reason: e.to_string(),
            })?;
        let mut source = DataSource {
            catalog: catalog.root().to_path_buf(),
            snapshot: snapshot.to_owned(),
            versions: pinned.versions,
            label_set: label_set.to_owned(),
            variant: set.header.variant.clone(),
            labels_from_snapshot: set.header.snapshot.clone(),
            labeling_version: set.header.labeling_version.clone(),
            tasks: Vec::new(),
            camera_px: None,
            focal_length_px: None,
            grid_period_s: None,
        };
        let sessions = session_spans(&ids, &valid);
        let n = ids.len();
        let (chunk_rows, mask_rows, raw_states) =
            chunk_rows(&sessions, &states, &actions, &valid, &stats, horizon);
        let norm = |rows: &[[f64; DIM]], nz: &mumi_labeling::Normalizer| -> Tensor {
            let flat: Vec<f32> = rows
                .iter()
                .flat_map(|r| nz.normalize(r).map(|x| x as f32))
                .collect();
            Tensor::from_slice(&flat).view([n as i64, DIM as i64])
        };
        let state = norm(&states, &stats.state);
        let delta_state = norm(&deltas, &stats.delta_state);
        let chunks = Tensor::from_slice(&chunk_rows).view([n as i64, horizon as i64, DIM as i64]);
        let mask = Tensor::from_slice(&mask_rows).view([n as i64, horizon as i64]);

        (source.tasks, source.focal_length_px) = tasks_and_lenses(catalog, &at, &sessions)?;
        source.grid_period_s = sessions.first().and_then(|s| {
            let stamps: Vec<i64> = set.rows[s.start..s.start + s.len]
                .iter()
                .map(|r| r.t_ns)
                .collect();
            mumi_labeling::grid_period_s(&stamps)
        });
        source.camera_px = match sessions.first() {
            Some(s) => camera_px(catalog, &at, &s.id)?,
            None => None,
        };
        let (chest, hand) = images(
            catalog,
            &at,
            &pinned.versions,
            &sessions,
            &frame_index,
            image_size,
            cache_dir,
            progress,
        )?;
        Ok(Self {
            source,
            stats,
            sessions,
            image_size,
            chest,
            hand,
            state,
            delta_state,
            chunks,
            mask,
            raw_states,
        })
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.raw_states.len()
    }

    /// Whether it holds no frame.
    pub fn is_empty(&self) -> bool {
        self.raw_states.is_empty()
    }

    /// Session ids, in order.
    pub fn session_ids(&self) -> Vec<String> {
        self.sessions.iter().map(|s| s.id.clone()).collect()
    }

    /// The training samples (rows with a valid action) of the named sessions.
    pub fn samples_of(&self, ids: &[String]) -> Vec<usize> {
        self.sessions
            .iter()
            .filter(|s| ids.contains(&s.id))
            .flat_map(|s| s.samples.iter().copied())
            .collect()
    }
}

/// The sessions of label rows sorted by session and frame, in that order: where each
/// starts, its length, and its rows with a valid action (the training samples).
fn session_spans(ids: &[String], valid: &[bool]) -> Vec<SessionSpan> {
    let mut sessions: Vec<SessionSpan> = Vec::new();
    for (row, id) in ids.iter().enumerate() {
        match sessions.last_mut() {
            Some(s) if &s.id == id => s.len += 1,
            _ => sessions.push(SessionSpan {
                id: id.clone(),
                start: row,
                len: 1,
                samples: Vec::new(),
            }),
        }
        if valid[row]
            && let Some(s) = sessions.last_mut()
        {
            s.samples.push(row);
        }
    }
    sessions
}

/// Every row's action chunk of `horizon`, normalised, with the labeling's own padding and
/// mask, chunked within its session: `(chunks, masks, raw states)`, flat f32 for the tensors.
fn chunk_rows(
    sessions: &[SessionSpan],
    states: &[[f64; DIM]],
    actions: &[[f64; DIM]],
    valid: &[bool],
    stats: &Stats,
    horizon: usize,
) -> (Vec<f32>, Vec<f32>, Vec<State>) {
    let n = states.len();
    let mut chunk_rows = Vec::with_capacity(n * horizon * DIM);
    let mut mask_rows = Vec::with_capacity(n * horizon);
    let mut raw_states = Vec::with_capacity(n);
    for s in sessions {
        let range = s.start..s.start + s.len;
        let labels = SessionLabels {
            // `fixed_rows` checked every row's width, so these parse.
            states: states[range.clone()]
                .iter()
                .filter_map(|r| State::from_slice(r))
                .collect(),
            delta_states: Vec::new(),
            actions: actions[range.clone()]
                .iter()
                .map(|r| Action::from_slice(r).unwrap_or(Action::hold(1.0)))
                .collect(),
            valid: valid[range.clone()].to_vec(),
            lateral_mps: Vec::new(),
            gripper_filled: 0,
        };
        raw_states.extend(labels.states.iter().copied());
        for t in 0..s.len {
            let (acts, mask) = chunk(&labels, t, horizon);
            for a in &acts {
                chunk_rows.extend(stats.action.normalize(&a.to_vec()).map(|x| x as f32));
            }
            mask_rows.extend(mask.iter().map(|&m| if m { 1f32 } else { 0.0 }));
        }
    }
    (chunk_rows, mask_rows, raw_states)
}

/// The distinct tasks of `sessions`, sorted, and the first session's cameras' focal lengths
/// (px; [`DataSource::focal_length_px`]).
fn tasks_and_lenses(
    catalog: &Catalog,
    at: &At,
    sessions: &[SessionSpan],
) -> Result<(Vec<String>, Option<[f64; 2]>), Error> {
    let records = catalog.session_records(at)?;
    let mut tasks: Vec<String> = records
        .iter()
        .filter(|r| sessions.iter().any(|s| s.id == r.session_id))
        .map(|r| r.task.clone())
        .collect();
    tasks.sort();
    tasks.dedup();
    let lenses = sessions.first().and_then(|first| {
        records
            .iter()
            .find(|r| r.session_id == first.id)
            .and_then(|r| r.focal_length_px)
    });
    Ok((tasks, lenses))
}

/// The chest camera's resolution in session `id`, from its first image.
fn camera_px(catalog: &Catalog, at: &At, id: &str) -> Result<Option<[u32; 2]>, Error> {
    let frames = catalog.frame_records(at, id, true)?;
    let Some(first) = frames.first() else {
        return Ok(None);
    };
    let size = Mat::from_slice(&first.chest_jpeg)
        .and_then(|buf| opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_COLOR))
        .map(|m| [m.cols() as u32, m.rows() as u32])
        .ok()
        .filter(|[w, h]| *w > 0 && *h > 0);
    Ok(size)
}

/// The cache key of a snapshot's images: the snapshot, its table versions, the sessions
/// (the ingest run of each is in the frames it pins) and the image size.
fn cache_key(
    versions: &TableVersions,
    snapshot: &str,
    sessions: &[SessionSpan],
    size: i64,
) -> String {
    let mut h = blake3::Hasher::new();
    h.update(snapshot.as_bytes());
    h.update(&versions.sessions.to_le_bytes());
    h.update(&versions.frames.to_le_bytes());
    h.update(&size.to_le_bytes());
    for s in sessions {
        h.update(s.id.as_bytes());
        h.update(&(s.len as u64).to_le_bytes());
    }
    let hex = h.finalize().to_hex();
    // The name is readable in the file name only when it is a valid catalog name (no path
    // separator or `..`; a catalog older than the name rule may hold others): the hash
    // tells entries apart either way.
    let readable = match mumi_catalog::check_name("snapshot", snapshot) {
        Ok(()) => snapshot,
        Err(_) => "snapshot",
    };
    format!("{readable}-{size}px-{}", &hex[..16])
}

#[allow(clippy::too_many_arguments)]
fn images(
    catalog: &Catalog,
    at: &At,
    versions: &TableVersions,
    sessions: &[SessionSpan],
    frame_index: &[i32],
    size: i64,
    cache_dir: &Path,
    progress: DecodeProgress,
) -> Result<(Tensor, Tensor), Error> {
    let n: usize = sessions.iter().map(|s| s.len).sum();
    let per = (3 * size * size) as usize;
    let path = cache_dir.join(format!(
        "{}.u8",
        cache_key(versions, &at_name(at), sessions, size)
    ));
    let shape = [n as i64, 3, size, size];
    if let Some(bytes) = read_cache(&path, n, per) {
        progress(n, n);
        let (c, h) = bytes.split_at(n * per);
        return Ok((
            Tensor::from_slice(c).view(shape),
            Tensor::from_slice(h).view(shape),
        ));
    }

    let mut chest = vec![0u8; n * per];
    let mut hand = vec![0u8; n * per];
    let done = std::sync::atomic::AtomicUsize::new(0);
    for s in sessions {
        let frames = catalog.frame_records(at, &s.id, true)?;
        let row_of: HashMap<i32, usize> = frames
            .iter()
            .enumerate()
            .map(|(r, f)| (f.frame_index, r))
            .collect();
        let out_c = &mut chest[s.start * per..(s.start + s.len) * per];
        let out_h = &mut hand[s.start * per..(s.start + s.len) * per];
        out_c
            .par_chunks_mut(per)
            .zip(out_h.par_chunks_mut(per))
            .enumerate()
            .try_for_each(|(k, (c, h))| -> Result<(), Error> {
                let fi = frame_index[s.start + k];
                let row = *row_of.get(&fi).ok_or_else(|| Error::MissingFrame {
                    session: s.id.clone(),
                    frame_index: fi,
                })?;
                let f = &frames[row];
                for (out, jpeg, cam) in [(c, &f.chest_jpeg, "chest"), (h, &f.hand_jpeg, "hand")] {
                    let img = decode_chw(jpeg, size).map_err(|reason| Error::Image {
                        session: s.id.clone(),
                        frame_index: fi,
                        camera: cam,
                        reason,
                    })?;
                    out.copy_from_slice(&img);
                }
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(d, n);
                Ok(())
            })?;
    }
    write_cache(&path, n, per, &chest, &hand);
    Ok((
        Tensor::from_slice(&chest).view(shape),
        Tensor::from_slice(&hand).view(shape),
    ))
}

fn at_name(at: &At) -> String {
    match at {
        At::Snapshot(s) => s.clone(),
        At::Latest => "latest".into(),
    }
}

fn read_cache(path: &Path, n: usize, per: usize) -> Option<Vec<u8>> {
    let mut f = std::fs::File::open(path).ok()?;
    let mut head = [0u8; 24];
    f.read_exact(&mut head).ok()?;
    let count = u64::from_le_bytes(head[8..16].try_into().ok()?) as usize;
    let size = u64::from_le_bytes(head[16..24].try_into().ok()?) as usize;
    if &head[..8] != CACHE_MAGIC || count != n || size != per {
        return None;
    }
    let mut bytes = Vec::with_capacity(2 * n * per);
    f.read_to_end(&mut bytes).ok()?;
    (bytes.len() == 2 * n * per).then_some(bytes)
}

/// Writes the cache atomically (a temporary file renamed); a cache that cannot be written
/// only costs the next run the decoding, so failures are logged, not raised.
fn write_cache(path: &Path, n: usize, per: usize, chest: &[u8], hand: &[u8]) {
    let write = || -> std::io::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        f.write_all(CACHE_MAGIC)?;
        f.write_all(&(n as u64).to_le_bytes())?;
        f.write_all(&(per as u64).to_le_bytes())?;
        f.write_all(chest)?;
        f.write_all(hand)?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    if let Err(e) = write() {
        tracing::warn!("image cache {path:?} not written: {e}");
    }
}

/// Images as the network sees them: `(batch, 3, crop, crop)` f32 in `[0, 1]`. With `offsets`
/// each image is cropped at its own `(row, col)`; without, at the centre.
pub fn crop(images: &Tensor, crop: i64, offsets: Option<&[(i64, i64)]>) -> Tensor {
    let size = images.size()[2];
    let out = match offsets {
        None => {
            let o = (size - crop) / 2;
            images.narrow(2, o, crop).narrow(3, o, crop)
        }
        Some(offs) => {
            let parts: Vec<Tensor> = offs
                .iter()
                .enumerate()
                .map(|(i, &(r, c))| images.get(i as i64).narrow(1, r, crop).narrow(2, c, crop))
                .collect();
            Tensor::stack(&parts, 0)
        }
    };
    out.to_kind(Kind::Float) / 255.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Vector;

    #[test]
    fn split_is_by_session_seeded_and_complete() {
        let ids: Vec<String> = (0..10).map(|i| format!("s{i}")).collect();
        let a = Split::by_session(&ids, 0.2, 7);
        assert_eq!((a.train.len(), a.val.len()), (8, 2));
        assert_eq!(a, Split::by_session(&ids, 0.2, 7));
        let mut all: Vec<String> = a.train.iter().chain(&a.val).cloned().collect();
        all.sort();
        let mut want = ids.clone();
        want.sort();
        assert_eq!(all, want);
        assert_ne!(a.val, Split::by_session(&ids, 0.2, 8).val);
        // At least one held out from two; none from one.
        assert_eq!(Split::by_session(&ids[..2], 0.1, 0).val.len(), 1);
        assert!(Split::by_session(&ids[..1], 0.1, 0).val.is_empty());
        assert!(Split::by_session(&ids, 0.0, 0).val.is_empty());
    }

    #[test]
    fn decode_resizes_to_rgb_planes() {
        // A 40x20 image, left half pure red, right half pure blue.
        let mut img = Mat::new_rows_cols_with_default(
            20,
            40,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::new(0.0, 0.0, 255.0, 0.0),
        )
        .unwrap();
        let mut right = Mat::roi_mut(&mut img, opencv::core::Rect::new(20, 0, 20, 20)).unwrap();
        right
            .set_to(
                &opencv::core::Scalar::new(255.0, 0.0, 0.0, 0.0),
                &opencv::core::no_array(),
            )
            .unwrap();
        let mut jpeg = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".png", &img, &mut jpeg, &Vector::new()).unwrap();
        let chw = decode_chw(jpeg.as_slice(), 8).unwrap();
        assert_eq!(chw.len(), 3 * 64);
        let (r, b) = (&chw[..64], &chw[128..]);
        assert_eq!((r[0], b[0]), (255, 0)); // top-left: red
        assert_eq!((r[7], b[7]), (0, 255)); // top-right: blue
        assert!(decode_chw(b"not an image", 8).is_err());
    }

    #[test]
    fn crops_centre_and_at_offsets() {
        let img = Tensor::arange(2 * 3 * 4 * 4, (Kind::Uint8, tch::Device::Cpu)).view([2, 3, 4, 4]);
        let c = crop(&img, 2, None);
        assert_eq!(c.size(), vec![2, 3, 2, 2]);
        let px = |t: &Tensor, i: i64| (t.double_value(&[i, 0, 0, 0]) * 255.0).round();
        assert_eq!(px(&c, 0), 5.0); // row 1, col 1
        let o = crop(&img, 2, Some(&[(0, 0), (2, 2)]));
        assert_eq!(px(&o, 0), 0.0);
        assert_eq!(px(&o, 1), 48.0 + 10.0);
    }
}
