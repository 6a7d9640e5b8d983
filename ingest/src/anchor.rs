//! Spatial anchoring (paper eq. 2-3): every board detection gives the board's pose in a node's
//! VIO world, `T^{W_i}_{tag}(t) = T^{W_i}_{I_i}(t) T^{I_i}_{C_i} T^{C_i}_{tag}(t)`; a robust
//! least-squares SE(3) average of them is the node's anchor, and the two anchors give
//! `T^{W_c}_{W_h} = T^{W_c}_{tag} (T^{W_h}_{tag})^{-1}`.

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Outlier rejection of the anchor average. A rig TOML sets it under `[anchor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnchorConfig {
    /// A sample is an outlier beyond this many robust sigmas (1.4826 · MAD) of the residuals.
    /// Default 3.
    pub sigma_k: f64,
    /// Residual floors below which nothing is rejected: translation, m. Default 0.01.
    pub min_translation_m: f64,
    /// Rotation floor, rad. Default 1° (0.01745).
    pub min_rotation_rad: f64,
    /// Hard limits: translation, m. Default 0.15 (a sample this far off is always wrong).
    pub max_translation_m: f64,
    /// Hard limit on rotation, rad. Default 10° (0.1745).
    pub max_rotation_rad: f64,
    /// Re-estimation rounds. Default 4.
    pub iterations: usize,
}

impl Default for AnchorConfig {
    fn default() -> Self {
        Self {
            sigma_k: 3.0,
            min_translation_m: 0.01,
            min_rotation_rad: 1f64.to_radians(),
            max_translation_m: 0.15,
            max_rotation_rad: 10f64.to_radians(),
            iterations: 4,
        }
    }
}

/// A node's anchor: the board in its VIO world, and how well the samples agree.
#[derive(Debug, Clone, PartialEq)]
pub struct Anchor {
    /// `T̂^{W_i}_{tag}`, m.
    pub world_from_tag: Isometry3<f64>,
    /// Samples kept.
    pub inliers: usize,
    /// Samples rejected.
    pub outliers: usize,
    /// RMS translation residual of the inliers, mm.
    pub rms_mm: f64,
    /// RMS rotation residual of the inliers, degrees.
    pub rms_deg: f64,
}

/// The least-squares mean of poses: translations averaged, rotations by the chordal L2 mean
/// (the principal eigenvector of `Σ q qᵀ`, Markley et al. 2007), which is sign-agnostic.
pub fn mean_pose(poses: &[Isometry3<f64>]) -> Option<Isometry3<f64>> {
    let weighted: Vec<(Isometry3<f64>, f64)> = poses.iter().map(|p| (*p, 1.0)).collect();
    weighted_mean_pose(&weighted)
}

/// [`mean_pose`] with a weight per pose (e.g. an inverse variance).
pub fn weighted_mean_pose(poses: &[(Isometry3<f64>, f64)]) -> Option<Isometry3<f64>> {
    let total: f64 = poses.iter().map(|(_, w)| w).sum();
    if poses.is_empty() || total.is_nan() || total <= 0.0 {
        return None;
    }
    let t = poses.iter().fold(Vector3::zeros(), |acc, (p, w)| {
        acc + p.translation.vector * *w
    }) / total;
    let mut m = Matrix4::zeros();
    for (p, w) in poses {
        let q = p.rotation.coords; // (i, j, k, w)
        m += q * q.transpose() * *w;
    }
    let eig = m.symmetric_eigen();
    let (imax, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(imax);
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[0], v[1], v[2]));
    Some(Isometry3::from_parts(Translation3::from(t), q))
}

fn residuals(samples: &[Isometry3<f64>], mean: &Isometry3<f64>) -> Vec<(f64, f64)> {
    samples
        .iter()
        .map(|s| {
            (
                (s.translation.vector - mean.translation.vector).norm(),
                s.rotation.angle_to(&mean.rotation),
            )
        })
        .collect()
}

/// The median ([`mumi_kinematics::quantile`] at one half); 0 without a finite value.
fn median(xs: Vec<f64>) -> f64 {
    mumi_kinematics::quantile(&xs, 0.5).unwrap_or(0.0)
}

/// The robust anchor of board poses in one VIO world: the mean, re-estimated after dropping
/// samples whose translation or rotation residual lies beyond `sigma_k` robust sigmas (or the
/// hard limits). `None` without samples.
pub fn robust_anchor(samples: &[Isometry3<f64>], cfg: &AnchorConfig) -> Option<Anchor> {
    let weighted: Vec<(Isometry3<f64>, f64)> = samples.iter().map(|p| (*p, 1.0)).collect();
    robust_anchor_weighted(&weighted, cfg)
}

/// [`robust_anchor`] with a weight per sample for the means (residuals are unweighted).
pub fn robust_anchor_weighted(
    samples: &[(Isometry3<f64>, f64)],
    cfg: &AnchorConfig,
) -> Option<Anchor> {
    let kept: Vec<(Isometry3<f64>, f64)> = samples
        .iter()
        .filter(|(p, w)| {
            p.translation.vector.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite())
                && w.is_finite()
                && *w > 0.0
        })
        .copied()
        .collect();
    let finite: Vec<Isometry3<f64>> = kept.iter().map(|(p, _)| *p).collect();
    let mut mean = weighted_mean_pose(&kept)?;
    // Start from the medoid-ish median of translations so gross outliers do not drag the seed.
    let med = Vector3::new(
        median(finite.iter().map(|p| p.translation.vector.x).collect()),
        median(finite.iter().map(|p| p.translation.vector.y).collect()),
        median(finite.iter().map(|p| p.translation.vector.z).collect()),
    );
    mean.translation.vector = med;
    let mut keep: Vec<bool> = vec![true; finite.len()];
    for _ in 0..cfg.iterations.max(1) {
        let res = residuals(&finite, &mean);
        let mad_t = 1.4826 * median(res.iter().map(|r| r.0).collect());
        let mad_r = 1.4826 * median(res.iter().map(|r| r.1).collect());
        let lim_t = (cfg.sigma_k * mad_t)
            .max(cfg.min_translation_m)
            .min(cfg.max_translation_m);
        let lim_r = (cfg.sigma_k * mad_r)
            .max(cfg.min_rotation_rad)
            .min(cfg.max_rotation_rad);
        keep = res.iter().map(|&(t, r)| t <= lim_t && r <= lim_r).collect();
        let inliers: Vec<(Isometry3<f64>, f64)> = kept
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| *p)
            .collect();
        match weighted_mean_pose(&inliers) {
            Some(m) => mean = m,
            None => break,
        }
    }
    let inliers: Vec<Isometry3<f64>> = finite
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect();
    if inliers.is_empty() {
        return None;
    }
    let res = residuals(&inliers, &mean);
    let n = res.len() as f64;
    let rms_m = (res.iter().map(|r| r.0 * r.0).sum::<f64>() / n).sqrt();
    let rms_rad = (res.iter().map(|r| r.1 * r.1).sum::<f64>() / n).sqrt();
    Some(Anchor {
        world_from_tag: mean,
        inliers: inliers.len(),
        outliers: samples.len() - inliers.len(),
        rms_mm: rms_m * 1e3,
        rms_deg: rms_rad.to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }

    #[test]
    fn mean_of_symmetric_perturbations_is_the_centre() {
        let c = pose(1.0, 2.0, 3.0, 0.1, -0.2, 0.3);
        let d = 0.01;
        let samples: Vec<_> = [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)]
            .iter()
            .map(|&(a, b)| c * pose(a, b, 0.0, a, b, 0.0))
            .collect();
        let m = mean_pose(&samples).unwrap();
        assert_relative_eq!(m.translation.vector, c.translation.vector, epsilon = 1e-4);
        assert!(m.rotation.angle_to(&c.rotation) < 1e-4);
        // Sign flips of the quaternions change nothing.
        let flipped: Vec<_> = samples
            .iter()
            .map(|p| {
                Isometry3::from_parts(
                    p.translation,
                    UnitQuaternion::new_unchecked(-p.rotation.into_inner()),
                )
            })
            .collect();
        let mf = mean_pose(&flipped).unwrap();
        assert!(mf.rotation.angle_to(&m.rotation) < 1e-9);
    }

    #[test]
    fn rejects_outliers_and_reports_residuals() {
        let truth = pose(0.5, -1.0, 1.2, 0.0, 0.0, 1.0);
        let mut samples: Vec<_> = (0..40)
            .map(|i| {
                let e = (i as f64 * 0.7).sin() * 0.003; // ±3 mm, ±0.17°
                truth * pose(e, -e, 0.5 * e, e, 0.0, -e)
            })
            .collect();
        samples.push(truth * pose(0.3, 0.0, 0.0, 0.0, 0.0, 0.0)); // a 30 cm outlier
        samples.push(truth * pose(0.0, 0.0, 0.0, 0.0, 0.5, 0.0)); // a 29° outlier
        let a = robust_anchor(&samples, &AnchorConfig::default()).unwrap();
        assert_eq!(a.outliers, 2);
        assert_eq!(a.inliers, 40);
        assert!((a.world_from_tag.translation.vector - truth.translation.vector).norm() < 1e-3);
        assert!(a.rms_mm > 1.0 && a.rms_mm < 5.0, "{}", a.rms_mm);
        assert!(a.rms_deg < 0.3);
        assert!(robust_anchor(&[], &AnchorConfig::default()).is_none());
    }
}
