//! Stage 3, detection: the ChArUco board (both nodes) and the fingertip markers (the hand) on
//! the images the grid picked, in parallel; more images when the grid's hold too few boards.

use std::borrow::Cow;

use mumi_catalog::{Metric, Quality};
use mumi_session::{
    ImageFrame, ImageReader, Intrinsics, Node, NodeRecording, Recording, SessionMeta,
};
use rayon::prelude::*;

use super::grid::Picks;
use crate::config::IngestConfig;
use crate::detect::{BoardObservation, Detection, Detector};

/// Per node, (image stamp, board observation) for each board seen; and (stamp, fingertip
/// distance m) for each hand image with the fingertips.
pub(super) struct Detections {
    pub boards: [Vec<(i64, BoardObservation)>; 2],
    pub fingers: Vec<(i64, f64)>,
}

/// Images read back from the files per batch of detection: what a detection pass holds.
const IMAGES_PER_BATCH: usize = 64;

/// Detects on every node with valid intrinsics, reading images the recording left in its
/// files through `images`; counts into `quality`.
pub(super) fn detect(
    rec: &Recording,
    images: Option<&ImageReader>,
    picks: &[Picks; 2],
    cfg: &IngestConfig,
    quality: &mut Quality,
) -> Detections {
    let mut out = Detections {
        boards: [Vec::new(), Vec::new()],
        fingers: Vec::new(),
    };
    if let Some(meta) = &rec.meta {
        for node in Node::ALL {
            let n = rec.node(node);
            let Some(k) = n.intrinsics.clone().filter(|k| k.is_valid()) else {
                continue;
            };
            let mut wanted: Vec<usize> = picks[node as usize]
                .iter()
                .flatten()
                .map(|(i, _)| *i)
                .collect();
            wanted.sort_unstable();
            wanted.dedup();
            let on = |indices: &[usize], fingers: bool| {
                on_images(n, images, indices, fingers, meta, &k, cfg)
            };
            let mut results = on(&wanted, node == Node::Hand);
            // Too few anchor samples on the grid's frames: look in the others too.
            let found = results
                .iter()
                .filter(|(_, r)| r.as_ref().is_some_and(|d| d.board.is_some()))
                .count();
            if found < cfg.detect.anchor_samples_min {
                let rest: Vec<usize> = (0..n.images.len())
                    .filter(|i| wanted.binary_search(i).is_err())
                    .collect();
                results.extend(on(&rest, false));
            }
            let mut bad_images = 0usize;
            for (stamp, r) in results {
                let Some(d) = r else {
                    bad_images += 1;
                    continue;
                };
                if let Some(b) = d.board {
                    out.boards[node as usize].push((stamp, b));
                }
                if let Some(f) = d.fingers {
                    out.fingers.push((stamp, f.distance_m));
                }
            }
            let i = node as usize;
            quality.set_node(Metric::BadImages, i, bad_images as f64);
            quality.set_node(Metric::BoardDetections, i, out.boards[i].len() as f64);
        }
    }
    quality.set(Metric::GripperDetections, out.fingers.len() as f64);
    out
}

/// Detection on some of a node's images, in parallel, [`IMAGES_PER_BATCH`] at a time (the
/// ones left in the files read back per batch): (stamp, detection or `None` for an image
/// that did not decode or could not be read back).
fn on_images(
    n: &NodeRecording,
    images: Option<&ImageReader>,
    indices: &[usize],
    fingers: bool,
    meta: &SessionMeta,
    k: &Intrinsics,
    cfg: &IngestConfig,
) -> Vec<(i64, Option<Detection>)> {
    let mut out = Vec::with_capacity(indices.len());
    for batch in indices.chunks(IMAGES_PER_BATCH) {
        let frames: Vec<&ImageFrame> = batch.iter().map(|&i| &n.images[i]).collect();
        // The bytes in memory borrowed, the others read back (none without a reader).
        let located: Vec<&ImageFrame> = frames.iter().copied().filter(|f| f.at.is_some()).collect();
        let mut read = match images {
            Some(reader) => reader.read(&located),
            None => Vec::new(),
        }
        .into_iter();
        let bytes: Vec<Option<Cow<[u8]>>> = frames
            .iter()
            .map(|f| match f.at {
                None => Some(Cow::Borrowed(f.data.as_slice())),
                Some(_) => read.next().and_then(Result::ok).map(Cow::Owned),
            })
            .collect();
        out.par_extend(frames.par_iter().zip(bytes.par_iter()).map_init(
            || Detector::new(meta, &cfg.detect).ok(),
            |det, (img, bytes)| {
                let r = det
                    .as_ref()
                    .zip(bytes.as_ref())
                    .and_then(|(d, b)| d.detect_jpeg(b, k, fingers).ok());
                (img.stamp_ns, r)
            },
        ));
    }
    out
}
