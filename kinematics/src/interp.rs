use nalgebra::{Isometry3, Translation3};

use crate::{Error, Result, hemisphere};

/// Interpolates between two poses: positions linearly, rotations by slerp (the short way).
/// `s` = 0 gives `a`, 1 gives `b`; both poses are in one frame.
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    // Slerp on the shorter arc: align b with a's hemisphere first.
    let qb = if a.rotation.coords.dot(&b.rotation.coords) < 0.0 {
        nalgebra::UnitQuaternion::new_unchecked(-b.rotation.into_inner())
    } else {
        b.rotation
    };
    let q = a.rotation.try_slerp(&qb, s, 1e-12).unwrap_or(a.rotation);
    Isometry3::from_parts(Translation3::from(t), q)
}

/// A timed sequence of SE(3) poses `parent_from_child(t)`: stamps in ns (strictly
/// increasing), poses in the parent frame its owner names (e.g. `W_c` for a chest VIO
/// trajectory). Sampled at arbitrary times with [`interpolate`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    stamps_ns: Vec<i64>,
    poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// A trajectory from its stamps (ns, strictly increasing) and poses.
    pub fn new(stamps_ns: Vec<i64>, poses: Vec<Isometry3<f64>>) -> Result<Self> {
        if stamps_ns.len() != poses.len() {
            return Err(Error::LengthMismatch {
                stamps: stamps_ns.len(),
                poses: poses.len(),
            });
        }
        if let Some(index) = stamps_ns.windows(2).position(|w| w[1] <= w[0]) {
            return Err(Error::StampsNotIncreasing {
                index: index + 1,
                prev_ns: stamps_ns[index],
                next_ns: stamps_ns[index + 1],
            });
        }
        Ok(Self { stamps_ns, poses })
    }

    /// Stamps, ns.
    pub fn stamps_ns(&self) -> &[i64] {
        &self.stamps_ns
    }

    /// Poses, in the trajectory's parent frame.
    pub fn poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.stamps_ns.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.stamps_ns.is_empty()
    }

    /// First and last stamp, ns.
    pub fn span_ns(&self) -> Option<(i64, i64)> {
        Some((*self.stamps_ns.first()?, *self.stamps_ns.last()?))
    }

    /// The pose at `t_ns`, interpolated between the two samples around it; `None` outside the
    /// span (no extrapolation).
    pub fn at(&self, t_ns: i64) -> Option<Isometry3<f64>> {
        let (first, last) = self.span_ns()?;
        if t_ns < first || t_ns > last {
            return None;
        }
        let i = self.stamps_ns.partition_point(|&s| s <= t_ns);
        if i == 0 {
            return Some(self.poses[0]);
        }
        let lo = i - 1;
        if self.stamps_ns[lo] == t_ns || lo + 1 == self.len() {
            return Some(self.poses[lo]);
        }
        let (t0, t1) = (self.stamps_ns[lo], self.stamps_ns[lo + 1]);
        let s = (t_ns - t0) as f64 / (t1 - t0) as f64;
        Some(interpolate(&self.poses[lo], &self.poses[lo + 1], s))
    }

    /// The trajectory with every pose mapped: `f(stamp_ns, pose)`.
    pub fn map(&self, mut f: impl FnMut(i64, &Isometry3<f64>) -> Isometry3<f64>) -> Self {
        let poses = self
            .stamps_ns
            .iter()
            .zip(&self.poses)
            .map(|(&t, p)| f(t, p))
            .collect();
        Self {
            stamps_ns: self.stamps_ns.clone(),
            poses,
        }
    }

    /// The rotations as `[w, x, y, z]`, each put on the hemisphere of its predecessor (the
    /// first with `w >= 0`), so component-wise filters see a continuous signal.
    pub fn continuous_quaternions(&self) -> Vec<[f64; 4]> {
        let mut out: Vec<[f64; 4]> = Vec::with_capacity(self.len());
        for pose in &self.poses {
            let q = pose.rotation;
            let q = match out.last() {
                None => hemisphere(q),
                Some(prev) => {
                    let dot = prev[0] * q.w + prev[1] * q.i + prev[2] * q.j + prev[3] * q.k;
                    if dot < 0.0 {
                        nalgebra::UnitQuaternion::new_unchecked(-q.into_inner())
                    } else {
                        q
                    }
                }
            };
            out.push(crate::quat_to_wxyz(&q));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pose(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    #[test]
    fn interpolates_position_and_rotation() {
        let traj = Trajectory::new(
            vec![0, 100, 300],
            vec![pose(0.0, 0.0), pose(1.0, 0.4), pose(3.0, 0.4)],
        )
        .unwrap();
        let mid = traj.at(50).unwrap();
        assert_relative_eq!(mid.translation.vector.x, 0.5, epsilon = 1e-12);
        assert_relative_eq!(mid.rotation.angle(), 0.2, epsilon = 1e-12);
        let later = traj.at(200).unwrap();
        assert_relative_eq!(later.translation.vector.x, 2.0, epsilon = 1e-12);
        assert_relative_eq!(traj.at(300).unwrap().translation.vector.x, 3.0);
        assert_relative_eq!(traj.at(0).unwrap().translation.vector.x, 0.0);
        assert!(traj.at(-1).is_none());
        assert!(traj.at(301).is_none());
    }

    #[test]
    fn slerp_takes_short_arc_across_double_cover() {
        let a = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1);
        let b = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let b_neg = UnitQuaternion::new_unchecked(-b.into_inner());
        let pa = Isometry3::from_parts(Translation3::identity(), a);
        let pb = Isometry3::from_parts(Translation3::identity(), b_neg);
        let mid = interpolate(&pa, &pb, 0.5);
        assert_relative_eq!(
            mid.rotation
                .angle_to(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2)),
            0.0,
            epsilon = 1e-9
        );
    }

    #[test]
    fn rejects_bad_stamps() {
        let err = Trajectory::new(vec![0, 10, 10], vec![pose(0.0, 0.0); 3]).unwrap_err();
        assert_eq!(
            err,
            Error::StampsNotIncreasing {
                index: 2,
                prev_ns: 10,
                next_ns: 10
            }
        );
        assert!(matches!(
            Trajectory::new(vec![0], vec![]),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn continuous_quaternions_have_no_sign_flips() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2);
        let flipped = UnitQuaternion::new_unchecked(-q.into_inner());
        let traj = Trajectory::new(
            vec![0, 1, 2],
            vec![
                Isometry3::from_parts(Translation3::identity(), q),
                Isometry3::from_parts(Translation3::identity(), flipped),
                Isometry3::from_parts(Translation3::identity(), q),
            ],
        )
        .unwrap();
        let qs = traj.continuous_quaternions();
        assert!(qs.iter().all(|q| q[0] > 0.0));
    }
}
