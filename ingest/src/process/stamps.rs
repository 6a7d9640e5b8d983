//! Stage 1, stamps: each node's stream health (gaps, backwards stamps, dropped frames), the
//! VIO position sigma, and the VIO trajectory as recorded (finite, sorted, deduplicated).

use mumi_catalog::{Metric, Quality};
use mumi_kinematics::Trajectory;
use mumi_session::{Node, OdomSample, Recording};
use nalgebra::Isometry3;

use super::percentile;

/// Measures every node's streams into `quality`; returns each node's VIO trajectory
/// `T^{W_i}_{I_i}`.
pub(super) fn measure(rec: &Recording, quality: &mut Quality) -> [Trajectory; 2] {
    let mut vio: [Trajectory; 2] = [Trajectory::default(), Trajectory::default()];
    for node in Node::ALL {
        let (n, i) = (rec.node(node), node as usize);
        let streams: [Vec<i64>; 3] = [
            n.images.iter().map(|i| i.stamp_ns).collect(),
            n.imu.iter().map(|i| i.stamp_ns).collect(),
            n.odometry.iter().map(|o| o.stamp_ns).collect(),
        ];
        let (mut jump_ms, mut backwards) = (0.0f64, 0usize);
        let (mut repeated, mut steps) = (0usize, 0usize);
        for s in &streams {
            let (gap, back) = stamp_health(s);
            jump_ms = jump_ms.max(gap);
            backwards += back;
            repeated += s.windows(2).filter(|w| w[1] == w[0]).count();
            steps += s.len().saturating_sub(1);
        }
        quality.set_node(Metric::StampJump, i, jump_ms);
        quality.set_node(Metric::StampsBackwards, i, backwards as f64);
        let repeated_pct = if steps == 0 {
            0.0
        } else {
            100.0 * repeated as f64 / steps as f64
        };
        quality.set_node(Metric::StampsRepeated, i, repeated_pct);
        let sigmas: Vec<f64> = n
            .odometry
            .iter()
            .map(|o| o.position_sigma_m() * 1e3)
            .collect();
        let sigma_max = sigmas.iter().copied().fold(0.0, f64::max);
        quality.set_node(Metric::VioSigmaMax, i, sigma_max);
        quality.set_node(Metric::VioSigmaP95, i, percentile(&sigmas, 0.95));
        quality.set_node(Metric::DroppedFrames, i, dropped_pct(&streams[0]));
        let (traj, nan) = vio_trajectory(&n.odometry);
        quality.set_node(Metric::NanPoses, i, nan as f64);
        vio[i] = traj;
    }
    vio
}

/// The positive steps of a stream's stamps, sorted.
fn sorted_steps(stamps: &[i64]) -> Vec<i64> {
    let mut d: Vec<i64> = stamps
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| d > 0)
        .collect();
    d.sort_unstable();
    d
}

/// Stamp health of one stream: (largest gap beyond the median period ms, backwards count).
fn stamp_health(stamps: &[i64]) -> (f64, usize) {
    if stamps.len() < 3 {
        return (0.0, 0);
    }
    let backwards = stamps.windows(2).filter(|w| w[1] < w[0]).count();
    let d = sorted_steps(stamps);
    let (Some(&period), Some(&max_gap)) = (d.get(d.len() / 2), d.last()) else {
        return (0.0, backwards);
    };
    (((max_gap - period) as f64 * 1e-6).max(0.0), backwards)
}

/// Camera frames missing, %: frames expected at the median rate over the span, against those
/// seen.
fn dropped_pct(stamps: &[i64]) -> f64 {
    let (Some(first), Some(last)) = (stamps.iter().min(), stamps.iter().max()) else {
        return 0.0;
    };
    let d = sorted_steps(stamps);
    match d.get(d.len() / 2) {
        Some(&period) => {
            let expected = ((last - first) as f64 / period as f64).round() + 1.0;
            (100.0 * (1.0 - stamps.len() as f64 / expected)).max(0.0)
        }
        None => 0.0,
    }
}

/// A VIO trajectory from odometry: finite samples, sorted by stamp, duplicates dropped; and
/// the count of non-finite poses.
fn vio_trajectory(odom: &[OdomSample]) -> (Trajectory, usize) {
    let mut samples: Vec<(i64, Isometry3<f64>)> = Vec::with_capacity(odom.len());
    let mut nan = 0;
    for o in odom {
        let p = &o.world_from_imu;
        if p.translation
            .vector
            .iter()
            .chain(p.rotation.coords.iter())
            .all(|v| v.is_finite())
        {
            samples.push((o.stamp_ns, *p));
        } else {
            nan += 1;
        }
    }
    samples.sort_by_key(|s| s.0);
    samples.dedup_by_key(|s| s.0);
    let (t, p): (Vec<i64>, Vec<Isometry3<f64>>) = samples.into_iter().unzip();
    (Trajectory::new(t, p).unwrap_or_default(), nan)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamp_health_finds_the_gap_and_the_backward_steps() {
        let ms = 1_000_000;
        let stamps = [0, 10 * ms, 20 * ms, 15 * ms, 30 * ms, 90 * ms, 100 * ms];
        let (gap_ms, backwards) = stamp_health(&stamps);
        assert_eq!(backwards, 1);
        assert!((gap_ms - 50.0).abs() < 1e-9, "{gap_ms}");
        // Every 10 ms over 0..100 ms but 4 missing: 7 of 11.
        let seen = [0, 10 * ms, 20 * ms, 30 * ms, 40 * ms, 90 * ms, 100 * ms];
        assert!((dropped_pct(&seen) - 100.0 * 4.0 / 11.0).abs() < 1e-9);
    }
}
