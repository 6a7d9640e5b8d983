//! Stage 2, grid: the frame grid both nodes cover (absolute multiples of the period), and the
//! image of each node nearest each grid stamp.

use mumi_catalog::{Metric, Quality};
use mumi_kinematics::Trajectory;
use mumi_session::{ImageFrame, Node, Recording};

/// For each grid stamp, the index of a node's nearest image and its offset, ms.
pub(super) type Picks = Vec<Option<(usize, f64)>>;

/// The grid stamps, ns, every `period_ns` over the span both nodes' images and VIO cover.
pub(super) fn grid(rec: &Recording, vio: &[Trajectory; 2], period_ns: i64) -> Vec<i64> {
    let span = |node: Node| -> Option<(i64, i64)> {
        let n = rec.node(node);
        let (v0, v1) = vio[node as usize].span_ns()?;
        let i0 = n.images.iter().map(|i| i.stamp_ns).min()?;
        let i1 = n.images.iter().map(|i| i.stamp_ns).max()?;
        Some((v0.max(i0), v1.min(i1)))
    };
    match (span(Node::Chest), span(Node::Hand)) {
        (Some((a0, a1)), Some((b0, b1))) if a0.max(b0) < a1.min(b1) => {
            let (t0, t1) = (a0.max(b0), a1.min(b1));
            // Anchored at absolute multiples of the period.
            let first = t0.div_euclid(period_ns) * period_ns
                + if t0.rem_euclid(period_ns) == 0 {
                    0
                } else {
                    period_ns
                };
            (0..)
                .map(|k| first + k * period_ns)
                .take_while(|&t| t <= t1)
                .collect()
        }
        _ => Vec::new(),
    }
}

/// Each node's image nearest each grid stamp; the largest offset goes into `quality`.
pub(super) fn pick_images(rec: &Recording, grid: &[i64], quality: &mut Quality) -> [Picks; 2] {
    let picks = Node::ALL.map(|node| {
        let images = &rec.node(node).images;
        let mut order: Vec<usize> = (0..images.len()).collect();
        order.sort_by_key(|&i| images[i].stamp_ns);
        nearest_images(images, &order, grid)
    });
    let sync_max_ms = picks
        .iter()
        .flatten()
        .flatten()
        .map(|(_, dt)| dt.abs())
        .fold(0.0, f64::max);
    quality.set(Metric::SyncMax, sync_max_ms);
    picks
}

/// The image nearest each grid stamp: (index into images, offset ms).
fn nearest_images(images: &[ImageFrame], order: &[usize], grid: &[i64]) -> Picks {
    let stamps: Vec<i64> = order.iter().map(|&i| images[i].stamp_ns).collect();
    grid.iter()
        .map(|&t| {
            let j = stamps.partition_point(|&s| s < t);
            let best = [j.checked_sub(1), (j < stamps.len()).then_some(j)]
                .into_iter()
                .flatten()
                .min_by_key(|&k| (stamps[k] - t).abs())?;
            Some((order[best], (stamps[best] - t) as f64 * 1e-6))
        })
        .collect()
}
