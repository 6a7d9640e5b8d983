//! The LeRobot v3.0 writer (the layout is in the crate documentation).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use deltalake_core::arrow::array::{
    Array, ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListBuilder,
    StringArray, StringBuilder,
};
use deltalake_core::arrow::datatypes::{DataType, Field, Schema};
use deltalake_core::arrow::record_batch::RecordBatch;
use deltalake_core::parquet::arrow::ArrowWriter;
use deltalake_core::parquet::file::properties::WriterProperties;
use mumi_catalog::{At, Catalog, LabelRecord};
use mumi_labeling::{ACTION_NAMES, DIM, STATE_NAMES};
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use serde_json::{Value, json};

use crate::{Error, Result};

/// The format version written (`info.json`'s `codebase_version`).
pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder (LeRobot's `DEFAULT_CHUNK_SIZE`).
const CHUNK_SIZE: usize = 1000;
/// A data file is closed at an episode boundary once past this size (LeRobot's default).
const DATA_FILE_MB: usize = 100;
/// The largest video file LeRobot expects (one episode's here), MB, for `info.json`.
const VIDEO_FILE_MB: usize = 200;
/// Bytes of one data row as written, before compression: 33 float32 and 5 int64/float32.
const ROW_BYTES: usize = 3 * DIM * 4 + 4 * 8 + 4;
/// The cameras: feature key and which JPEG of a frame.
const CAMERAS: [(&str, Camera); 2] = [
    ("observation.images.chest", Camera::Chest),
    ("observation.images.hand", Camera::Hand),
];

#[derive(Debug, Clone, Copy)]
enum Camera {
    Chest,
    Hand,
}

/// Settings of a LeRobot export.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotOptions {
    /// `info.json`'s `robot_type`. Default `mobile_umi` (a hand-held rig's demonstrations
    /// for a differential-drive base with an arm).
    pub robot_type: String,
    /// The videos' FourCC. Default `mp4v` (MPEG-4 Part 2, which every FFmpeg decodes and
    /// Debian's OpenCV encodes).
    pub fourcc: [char; 4],
}

impl Default for LeRobotOptions {
    fn default() -> Self {
        Self {
            robot_type: "mobile_umi".into(),
            fourcc: ['m', 'p', '4', 'v'],
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    /// The dataset folder.
    pub out: PathBuf,
    /// Episodes (one per labelled session).
    pub episodes: usize,
    /// Frames over all episodes.
    pub frames: usize,
    /// The frame rate, Hz (the catalog's grid rate).
    pub fps: u32,
    /// The task strings, in `task_index` order.
    pub tasks: Vec<String>,
    /// Bytes written.
    pub bytes: u64,
}

/// Running min/max/sum/sum² per dimension.
#[derive(Debug, Clone)]
struct Moments {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    count: u64,
}

impl Moments {
    fn new(dim: usize) -> Self {
        Self {
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            count: 0,
        }
    }

    fn push(&mut self, x: &[f64]) {
        for (i, v) in x.iter().enumerate() {
            self.min[i] = self.min[i].min(*v);
            self.max[i] = self.max[i].max(*v);
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
        }
        self.count += 1;
    }

    /// Adds a sample's per-dimension min, max, mean and mean square over `n` values.
    fn push_summary(&mut self, min: &[f64], max: &[f64], mean: &[f64], mean_sq: &[f64], n: u64) {
        for i in 0..self.min.len() {
            self.min[i] = self.min[i].min(min[i]);
            self.max[i] = self.max[i].max(max[i]);
            self.sum[i] += mean[i] * n as f64;
            self.sum_sq[i] += mean_sq[i] * n as f64;
        }
        self.count += n;
    }

    fn merge(&mut self, o: &Moments) {
        for i in 0..self.min.len() {
            self.min[i] = self.min[i].min(o.min[i]);
            self.max[i] = self.max[i].max(o.max[i]);
            self.sum[i] += o.sum[i];
            self.sum_sq[i] += o.sum_sq[i];
        }
        self.count += o.count;
    }

    fn mean(&self) -> Vec<f64> {
        let n = self.count.max(1) as f64;
        self.sum.iter().map(|s| s / n).collect()
    }

    fn std(&self) -> Vec<f64> {
        let n = self.count.max(1) as f64;
        self.sum
            .iter()
            .zip(&self.sum_sq)
            .map(|(s, q)| (q / n - (s / n).powi(2)).max(0.0).sqrt())
            .collect()
    }
}

/// One episode's numeric columns.
#[derive(Debug, Default)]
struct Columns {
    state: Vec<f32>,
    delta: Vec<f32>,
    action: Vec<f32>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
}

impl Columns {
    fn len(&self) -> usize {
        self.timestamp.len()
    }

    fn append(&mut self, o: Columns) {
        self.state.extend(o.state);
        self.delta.extend(o.delta);
        self.action.extend(o.action);
        self.timestamp.extend(o.timestamp);
        self.frame_index.extend(o.frame_index);
        self.episode_index.extend(o.episode_index);
        self.index.extend(o.index);
        self.task_index.extend(o.task_index);
    }
}

/// One episode's row of `meta/episodes`.
#[derive(Debug)]
struct EpisodeMeta {
    index: usize,
    session_id: String,
    task: String,
    length: usize,
    from: usize,
    data_file: (usize, usize),
    stats: BTreeMap<&'static str, Moments>,
    /// Per camera, the episode's per-channel pixel moments (in [0, 1]).
    image_stats: BTreeMap<&'static str, Moments>,
}

/// The numeric features: key, dimension names (`None`: a scalar).
fn numeric_features() -> Vec<(&'static str, &'static str, Option<&'static [&'static str]>)> {
    vec![
        ("observation.state", "float32", Some(&STATE_NAMES[..])),
        (
            "observation.delta_state",
            "float32",
            Some(&ACTION_NAMES[..]),
        ),
        ("action", "float32", Some(&ACTION_NAMES[..])),
        ("timestamp", "float32", None),
        ("frame_index", "int64", None),
        ("episode_index", "int64", None),
        ("index", "int64", None),
        ("task_index", "int64", None),
    ]
}

/// The task string of a catalog task name (`turn_off_the_light` → `turn off the light`).
fn task_text(task: &str) -> String {
    task.replace('_', " ")
}

fn chunk_file(n: usize) -> (usize, usize) {
    (n / CHUNK_SIZE, n % CHUNK_SIZE)
}

fn rel_path(kind: &str, key: Option<&str>, (chunk, file): (usize, usize), ext: &str) -> String {
    match key {
        Some(k) => format!("{kind}/{k}/chunk-{chunk:03}/file-{file:03}.{ext}"),
        None => format!("{kind}/chunk-{chunk:03}/file-{file:03}.{ext}"),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        source,
        path: path.to_path_buf(),
    }
}

/// Writes `batch` to `path` (parents created); its schema's metadata goes with it.
fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let pe = |e: &dyn std::fmt::Display| Error::Parquet {
        reason: e.to_string(),
        path: path.to_path_buf(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let file = std::fs::File::create(path).map_err(io(path))?;
    let props = WriterProperties::builder().build();
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(|e| pe(&e))?;
    w.write(batch).map_err(|e| pe(&e))?;
    w.close().map_err(|e| pe(&e))?;
    Ok(())
}

fn fixed_list(values: Vec<f32>, dim: usize) -> Result<ArrayRef, String> {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    FixedSizeListArray::try_new(item, dim as i32, Arc::new(Float32Array::from(values)), None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| e.to_string())
}

fn data_batch(c: Columns) -> Result<RecordBatch, String> {
    let list = |n: &str| {
        Field::new(
            n,
            DataType::FixedSizeList(
                Arc::new(Field::new("item", DataType::Float32, true)),
                DIM as i32,
            ),
            false,
        )
    };
    let schema = Arc::new(Schema::new(vec![
        list("observation.state"),
        list("observation.delta_state"),
        list("action"),
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        fixed_list(c.state, DIM)?,
        fixed_list(c.delta, DIM)?,
        fixed_list(c.action, DIM)?,
        Arc::new(Float32Array::from(c.timestamp)),
        Arc::new(Int64Array::from(c.frame_index)),
        Arc::new(Int64Array::from(c.episode_index)),
        Arc::new(Int64Array::from(c.index)),
        Arc::new(Int64Array::from(c.task_index)),
    ];
    RecordBatch::try_new(schema, columns).map_err(|e| e.to_string())
}

/// The stats of one feature as LeRobot's JSON: arrays shaped like the feature (`(3, 1, 1)`
/// per channel for images).
fn stats_json(m: &Moments, image: bool) -> Value {
    let shape = |v: Vec<f64>| -> Value {
        if image {
            Value::from(v.into_iter().map(|x| json!([[x]])).collect::<Vec<_>>())
        } else {
            Value::from(v)
        }
    };
    json!({
        "min": shape(m.min.clone()),
        "max": shape(m.max.clone()),
        "mean": shape(m.mean()),
        "std": shape(m.std()),
        "count": [m.count],
    })
}

/// Decodes a JPEG to BGR, naming `what` on failure.
fn decode(jpeg: &[u8], what: &dyn Fn() -> String) -> Result<Mat> {
    let cv = |e: opencv::Error| Error::Video {
        what: what(),
        reason: e.to_string(),
    };
    let buf = Mat::from_slice(jpeg).map_err(cv)?;
    let bgr = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_COLOR).map_err(cv)?;
    if bgr.empty() {
        return Err(Error::Video {
            what: what(),
            reason: format!("{} bytes do not decode as an image", jpeg.len()),
        });
    }
    Ok(bgr)
}

/// A frame's per-channel (RGB) min, max, mean and mean square, in [0, 1].
fn channel_summary(bgr: &Mat) -> opencv::Result<[[f64; 3]; 4]> {
    let mut planes: Vector<Mat> = Vector::new();
    opencv::core::split(bgr, &mut planes)?;
    let mut out = [[0.0; 3]; 4];
    for (c, plane) in planes.iter().enumerate().take(3) {
        let rgb = 2 - c; // BGR → RGB
        let (mut lo, mut hi) = (0.0, 0.0);
        opencv::core::min_max_loc(
            &plane,
            Some(&mut lo),
            Some(&mut hi),
            None,
            None,
            &opencv::core::no_array(),
        )?;
        let mut mean = Mat::default();
        let mut std = Mat::default();
        opencv::core::mean_std_dev(&plane, &mut mean, &mut std, &opencv::core::no_array())?;
        let (m, s) = (*mean.at::<f64>(0)? / 255.0, *std.at::<f64>(0)? / 255.0);
        out[0][rgb] = lo / 255.0;
        out[1][rgb] = hi / 255.0;
        out[2][rgb] = m;
        out[3][rgb] = s * s + m * m;
    }
    Ok(out)
}

/// Writes one episode's video of `camera` from its frames' JPEGs; returns its size (width,
/// height) and the episode's per-channel image moments: each frame adds its own min, max,
/// mean and mean square, so `count` counts frames (LeRobot's convention).
fn write_video(
    path: &Path,
    jpegs: &[&[u8]],
    fps: u32,
    opts: &LeRobotOptions,
    what: &dyn Fn(usize) -> String,
) -> Result<((i32, i32), Moments)> {
    let verr = |e: opencv::Error| Error::Video {
        what: format!("{path:?}"),
        reason: e.to_string(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let [a, b, c, d] = opts.fourcc;
    let fourcc = opencv::videoio::VideoWriter::fourcc(a, b, c, d).map_err(verr)?;
    let mut writer: Option<opencv::videoio::VideoWriter> = None;
    let mut size = (0, 0);
    let mut moments = Moments::new(3);
    for (i, jpeg) in jpegs.iter().enumerate() {
        let bgr = decode(jpeg, &|| what(i))?;
        let this = (bgr.cols(), bgr.rows());
        let w = match &mut writer {
            Some(w) => {
                if this != size {
                    return Err(Error::Video {
                        what: what(i),
                        reason: format!(
                            "{}x{} where the episode's first frame is {}x{}: a video has one size",
                            this.0, this.1, size.0, size.1
                        ),
                    });
                }
                w
            }
            None => {
                size = this;
                let w = opencv::videoio::VideoWriter::new(
                    path.as_os_str(),
                    fourcc,
                    f64::from(fps),
                    Size::new(size.0, size.1),
                    true,
                )
                .map_err(verr)?;
                if !w.is_opened().map_err(verr)? {
                    return Err(Error::Video {
                        what: format!("{path:?}"),
                        reason: format!(
                            "OpenCV cannot open a {}{}{}{} writer (its FFmpeg backend)",
                            a, b, c, d
                        ),
                    });
                }
                writer.insert(w)
            }
        };
        w.write(&bgr).map_err(verr)?;
        let [lo, hi, mean, mean_sq] = channel_summary(&bgr).map_err(|e| Error::Video {
            what: what(i),
            reason: e.to_string(),
        })?;
        moments.push_summary(&lo, &hi, &mean, &mean_sq, 1);
    }
    if let Some(mut w) = writer {
        w.release().map_err(verr)?;
    }
    Ok((size, moments))
}

/// Exports label set `label_set` as pinned by snapshot `snapshot` into `out` (a new or empty
/// folder) as a LeRobot v3.0 dataset; `progress(done, total)` counts episodes.
pub fn export_lerobot(
    catalog: &Catalog,
    snapshot: &str,
    label_set: &str,
    out: &Path,
    opts: &LeRobotOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Exported> {
    if out.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(Error::NotEmpty {
            path: out.to_path_buf(),
        });
    }
    let unfit = |reason: String| Error::Unfit {
        label_set: label_set.into(),
        reason,
    };
    let at = At::Snapshot(snapshot.into());
    let pinned = catalog.snapshot(snapshot)?;
    let set = catalog.label_set(&at, label_set)?;
    let sessions: HashMap<String, mumi_catalog::SessionRecord> = catalog
        .session_records(&at)?
        .into_iter()
        .map(|s| (s.session_id.clone(), s))
        .collect();

    // Episodes: the rows of each session, in the set's order.
    let mut episodes: Vec<(String, Vec<&LabelRecord>)> = Vec::new();
    for row in &set.rows {
        match episodes.last_mut() {
            Some((id, rows)) if *id == row.session_id => rows.push(row),
            _ => episodes.push((row.session_id.clone(), vec![row])),
        }
    }
    if episodes.is_empty() {
        return Err(unfit("no rows".into()));
    }
    // One integer frame rate: the grid's.
    let mut periods: Vec<i64> = Vec::new();
    for (id, rows) in &episodes {
        let period = sessions
            .get(id)
            .and_then(|s| s.grid_period_ns)
            .or_else(|| rows.windows(2).next().map(|w| w[1].t_ns - w[0].t_ns))
            .ok_or_else(|| unfit(format!("session {id}: no grid period")))?;
        for w in rows.windows(2) {
            if w[1].frame_index != w[0].frame_index + 1 || w[1].t_ns - w[0].t_ns != period {
                return Err(unfit(format!(
                    "session {id}: frames {} and {} are not one grid step apart",
                    w[0].frame_index, w[1].frame_index
                )));
            }
        }
        periods.push(period);
    }
    let period = periods[0];
    if periods.iter().any(|p| *p != period) || period <= 0 || 1_000_000_000 % period != 0 {
        return Err(unfit(format!(
            "LeRobot needs one integer frame rate; grid periods {:?} ns",
            periods.iter().collect::<std::collections::BTreeSet<_>>()
        )));
    }
    let fps = (1_000_000_000 / period) as u32;

    let mut tasks: Vec<String> = Vec::new();
    let mut data = Columns::default();
    let mut data_file = 0usize;
    let mut data_files: Vec<(usize, Columns)> = Vec::new();
    let mut metas: Vec<EpisodeMeta> = Vec::new();
    let mut totals: BTreeMap<&'static str, Moments> = BTreeMap::new();
    let mut image_totals: BTreeMap<&'static str, Moments> = BTreeMap::new();
    let mut image_sizes: BTreeMap<&'static str, (i32, i32)> = BTreeMap::new();
    let mut frames_total = 0usize;
    for (e, (id, rows)) in episodes.iter().enumerate() {
        progress(e, episodes.len());
        let task = sessions
            .get(id)
            .map(|s| task_text(&s.task))
            .ok_or_else(|| unfit(format!("session {id} is not in snapshot {snapshot:?}")))?;
        let task_index = match tasks.iter().position(|t| *t == task) {
            Some(i) => i,
            None => {
                tasks.push(task.clone());
                tasks.len() - 1
            }
        };
        // The images of the labelled frames, both cameras.
        let frames: HashMap<i32, mumi_catalog::FrameRecord> = catalog
            .frame_records(&at, id, true)?
            .into_iter()
            .map(|f| (f.frame_index, f))
            .collect();
        let mut picked = Vec::with_capacity(rows.len());
        for r in rows {
            picked.push(frames.get(&r.frame_index).ok_or_else(|| {
                unfit(format!(
                    "session {id}: frame {} has no images",
                    r.frame_index
                ))
            })?);
        }
        let mut image_stats: BTreeMap<&'static str, Moments> = BTreeMap::new();
        for (key, camera) in CAMERAS {
            let jpegs: Vec<&[u8]> = picked
                .iter()
                .map(|f| match camera {
                    Camera::Chest => f.chest_jpeg.as_slice(),
                    Camera::Hand => f.hand_jpeg.as_slice(),
                })
                .collect();
            let path = out.join(rel_path("videos", Some(key), chunk_file(e), "mp4"));
            let (size, m) = write_video(&path, &jpegs, fps, opts, &|i| {
                format!("session {id} frame {} ({key})", rows[i].frame_index)
            })?;
            if let Some(first) = image_sizes.insert(key, size)
                && first != size
            {
                return Err(unfit(format!(
                    "{key}: session {id} is {}x{}, earlier ones {}x{}",
                    size.0, size.1, first.0, first.1
                )));
            }
            image_totals
                .entry(key)
                .or_insert_with(|| Moments::new(3))
                .merge(&m);
            image_stats.insert(key, m);
        }

        // The numeric columns and their per-episode stats.
        let mut c = Columns::default();
        let mut stats: BTreeMap<&'static str, Moments> = BTreeMap::new();
        for (k, r) in rows.iter().enumerate() {
            let t = k as f64 / f64::from(fps);
            let g = frames_total + k;
            c.state.extend(r.state.iter().map(|v| *v as f32));
            c.delta.extend(r.delta_state.iter().map(|v| *v as f32));
            c.action.extend(r.action.iter().map(|v| *v as f32));
            c.timestamp.push(t as f32);
            c.frame_index.push(k as i64);
            c.episode_index.push(e as i64);
            c.index.push(g as i64);
            c.task_index.push(task_index as i64);
            let f32s = |v: &[f64]| v.iter().map(|x| f64::from(*x as f32)).collect::<Vec<_>>();
            let entries: [(&'static str, Vec<f64>); 8] = [
                ("observation.state", f32s(&r.state)),
                ("observation.delta_state", f32s(&r.delta_state)),
                ("action", f32s(&r.action)),
                ("timestamp", vec![f64::from(t as f32)]),
                ("frame_index", vec![k as f64]),
                ("episode_index", vec![e as f64]),
                ("index", vec![g as f64]),
                ("task_index", vec![task_index as f64]),
            ];
            for (key, v) in entries {
                stats
                    .entry(key)
                    .or_insert_with(|| Moments::new(v.len()))
                    .push(&v);
            }
        }
        for (key, m) in &stats {
            totals
                .entry(key)
                .or_insert_with(|| Moments::new(m.min.len()))
                .merge(m);
        }
        // Close the data file at this boundary once it is full.
        if data.len() > 0 && (data.len() + c.len()) * ROW_BYTES > DATA_FILE_MB << 20 {
            data_files.push((data_file, std::mem::take(&mut data)));
            data_file += 1;
        }
        metas.push(EpisodeMeta {
            index: e,
            session_id: id.clone(),
            task,
            length: rows.len(),
            from: frames_total,
            data_file: chunk_file(data_file),
            stats,
            image_stats,
        });
        frames_total += rows.len();
        data.append(c);
    }
    data_files.push((data_file, data));
    progress(episodes.len(), episodes.len());

    for (n, c) in data_files {
        let path = out.join(rel_path("data", None, chunk_file(n), "parquet"));
        let batch = data_batch(c).map_err(|reason| Error::Parquet {
            reason,
            path: path.clone(),
        })?;
        write_parquet(&path, &batch)?;
    }
    write_episodes(out, &metas, fps)?;
    write_tasks(out, &tasks)?;

    // stats.json and info.json.
    let mut stats = serde_json::Map::new();
    for (key, m) in &totals {
        stats.insert((*key).into(), stats_json(m, false));
    }
    for (key, m) in &image_totals {
        stats.insert((*key).into(), stats_json(m, true));
    }
    write_json(&out.join("meta/stats.json"), &Value::Object(stats))?;
    let mut features = serde_json::Map::new();
    for (key, dtype, names) in numeric_features() {
        let shape = names.map_or(1, <[&str]>::len);
        features.insert(
            key.into(),
            json!({"dtype": dtype, "shape": [shape], "names": names}),
        );
    }
    for (key, _) in CAMERAS {
        let (w, h) = image_sizes.get(key).copied().unwrap_or_default();
        let [a, b, c, d] = opts.fourcc;
        features.insert(
            key.into(),
            json!({
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": format!("{a}{b}{c}{d}"),
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": false,
                },
            }),
        );
    }
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": opts.robot_type,
        "total_episodes": metas.len(),
        "total_frames": frames_total,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNK_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": fps,
        "splits": {"train": format!("0:{}", metas.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
        "mumi": {
            "exported_by": concat!("mumi-export/", env!("CARGO_PKG_VERSION")),
            "catalog": catalog.root().display().to_string(),
            "snapshot": snapshot,
            "table_versions": {
                "sessions": pinned.versions.sessions,
                "frames": pinned.versions.frames,
                "labels": pinned.versions.labels,
            },
            "label_set": label_set,
            "hand_frame": set.header.variant,
            "labels_built_from": set.header.snapshot,
            "labeling_version": set.header.labeling_version,
            "sessions": metas.iter().map(|m| m.session_id.clone()).collect::<Vec<_>>(),
        },
    });
    write_json(&out.join("meta/info.json"), &info)?;
    Ok(Exported {
        out: out.to_path_buf(),
        episodes: metas.len(),
        frames: frames_total,
        fps,
        tasks,
        bytes: dir_bytes(out),
    })
}

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

fn write_json(path: &Path, value: &Value) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Parquet {
        reason: e.to_string(),
        path: path.to_path_buf(),
    })?;
    std::fs::write(path, text).map_err(io(path))
}

/// `meta/tasks.parquet`: `task_index` with the task strings as the pandas index LeRobot
/// reads (`tasks.iloc[i].name`): pandas' own metadata in the Arrow schema, as pandas writes it.
fn write_tasks(out: &Path, tasks: &[String]) -> Result<()> {
    let path = out.join("meta/tasks.parquet");
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "mumi-export", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.0.0",
    });
    let schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("__index_level_0__", DataType::Utf8, false),
        ],
        [("pandas".to_owned(), pandas.to_string())].into(),
    ));
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks)),
        ],
    )
    .map_err(|e| Error::Parquet {
        reason: e.to_string(),
        path: path.clone(),
    })?;
    write_parquet(&path, &batch)
}

/// `meta/episodes/chunk-000/file-000.parquet`: one row per episode.
fn write_episodes(out: &Path, metas: &[EpisodeMeta], fps: u32) -> Result<()> {
    let path = out.join(rel_path("meta/episodes", None, (0, 0), "parquet"));
    let pe = |reason: String| Error::Parquet {
        reason,
        path: path.clone(),
    };
    let int = |f: &dyn Fn(&EpisodeMeta) -> usize| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            metas.iter().map(|m| f(m) as i64),
        ))
    };
    let float = |f: &dyn Fn(&EpisodeMeta) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(metas.iter().map(f)))
    };
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    let mut push = |name: String, dt: DataType, a: ArrayRef| {
        fields.push(Field::new(name, dt, true));
        columns.push(a);
    };
    push("episode_index".into(), DataType::Int64, int(&|m| m.index));
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for m in metas {
        tasks.values().append_value(&m.task);
        tasks.append(true);
    }
    let tasks = tasks.finish();
    push("tasks".into(), tasks.data_type().clone(), Arc::new(tasks));
    push("length".into(), DataType::Int64, int(&|m| m.length));
    push(
        "data/chunk_index".into(),
        DataType::Int64,
        int(&|m| m.data_file.0),
    );
    push(
        "data/file_index".into(),
        DataType::Int64,
        int(&|m| m.data_file.1),
    );
    push(
        "dataset_from_index".into(),
        DataType::Int64,
        int(&|m| m.from),
    );
    push(
        "dataset_to_index".into(),
        DataType::Int64,
        int(&|m| m.from + m.length),
    );
    for (key, _) in CAMERAS {
        push(
            format!("videos/{key}/chunk_index"),
            DataType::Int64,
            int(&|m| chunk_file(m.index).0),
        );
        push(
            format!("videos/{key}/file_index"),
            DataType::Int64,
            int(&|m| chunk_file(m.index).1),
        );
        push(
            format!("videos/{key}/from_timestamp"),
            DataType::Float64,
            float(&|_| 0.0),
        );
        push(
            format!("videos/{key}/to_timestamp"),
            DataType::Float64,
            float(&|m| m.length as f64 / f64::from(fps)),
        );
    }
    push(
        "meta/episodes/chunk_index".into(),
        DataType::Int64,
        int(&|_| 0),
    );
    push(
        "meta/episodes/file_index".into(),
        DataType::Int64,
        int(&|_| 0),
    );
    // Flattened per-episode stats: a numeric feature's as lists, an image's shaped `(3, 1, 1)`
    // per channel as LeRobot writes them (and as `stats.json` holds the dataset's); `count` is
    // the episode's frames either way.
    type Stat = fn(&Moments) -> Vec<f64>;
    let stats: [(&str, Stat); 5] = [
        ("min", |m| m.min.clone()),
        ("max", |m| m.max.clone()),
        ("mean", Moments::mean),
        ("std", Moments::std),
        ("count", |m| vec![m.count as f64]),
    ];
    let numeric = numeric_features()
        .into_iter()
        .map(|(key, _, _)| (key, false));
    let images = CAMERAS.iter().map(|(key, _)| (*key, true));
    for (key, image) in numeric.chain(images) {
        for (stat, f) in stats {
            let per_episode = metas.iter().map(|m| {
                let moments = if image {
                    m.image_stats.get(key)
                } else {
                    m.stats.get(key)
                };
                moments.map(f).unwrap_or_default()
            });
            let a: ArrayRef = if image && stat != "count" {
                let mut b = ListBuilder::new(ListBuilder::new(ListBuilder::new(
                    deltalake_core::arrow::array::Float64Builder::new(),
                )));
                for v in per_episode {
                    for x in v {
                        b.values().values().values().append_value(x);
                        b.values().values().append(true);
                        b.values().append(true);
                    }
                    b.append(true);
                }
                Arc::new(b.finish())
            } else {
                let mut b = ListBuilder::new(deltalake_core::arrow::array::Float64Builder::new());
                for v in per_episode {
                    b.values().append_slice(&v);
                    b.append(true);
                }
                Arc::new(b.finish())
            };
            push(format!("stats/{key}/{stat}"), a.data_type().clone(), a);
        }
    }
    push(
        "mumi/session_id".into(),
        DataType::Utf8,
        Arc::new(StringArray::from_iter_values(
            metas.iter().map(|m| m.session_id.as_str()),
        )),
    );
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)
        .map_err(|e| pe(e.to_string()))?;
    write_parquet(&path, &batch)
}
