use std::f64::consts::PI;
use std::ops::Mul;

use nalgebra::{Isometry3, Vector2};
use serde::{Deserialize, Serialize};

/// A planar pose `(x, y, yaw)`: metres and radians, in the frame named by its binding
/// (e.g. `w_from_base: Se2` is the base in the chest VIO world `W_c`). `yaw_rad` is kept in
/// `(-π, π]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Se2 {
    /// Translation along x, m.
    pub x_m: f64,
    /// Translation along y, m.
    pub y_m: f64,
    /// Heading about +z, rad, in `(-π, π]`.
    pub yaw_rad: f64,
}

impl Se2 {
    /// A pose from its parts; the yaw is wrapped into `(-π, π]`.
    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            yaw_rad: wrap_angle(yaw_rad),
        }
    }

    /// The identity pose.
    pub fn identity() -> Self {
        Self::default()
    }

    /// The SE(3)→SE(2) projection of a camera pose `world_from_camera` (optical frame: z
    /// forward) in a gravity-aligned world (z up): the camera centre on the ground plane, and
    /// the heading of the optical axis projected on that plane. A camera looking straight
    /// down (up) has no such heading; its yaw is then that of the image's up (down) direction,
    /// which is where the optical axis pointed before the camera pitched through vertical.
    pub fn from_camera_pose(world_from_camera: &Isometry3<f64>) -> Self {
        let t = world_from_camera.translation.vector;
        let rot = world_from_camera.rotation;
        let optical_axis = rot * nalgebra::Vector3::z();
        let yaw = if optical_axis.xy().norm() > 1e-9 {
            optical_axis.y.atan2(optical_axis.x)
        } else {
            let down = rot * nalgebra::Vector3::y();
            // Pitched down from level, image up (-y) points forward; pitched up, image down.
            let dir = if optical_axis.z > 0.0 { down } else { -down };
            dir.y.atan2(dir.x)
        };
        Self::new(t.x, t.y, yaw)
    }

    /// The inverse pose: `b_from_a` for `self = a_from_b`.
    pub fn inverse(&self) -> Self {
        let (s, c) = self.yaw_rad.sin_cos();
        Self::new(
            -(c * self.x_m + s * self.y_m),
            s * self.x_m - c * self.y_m,
            -self.yaw_rad,
        )
    }

    /// `self⁻¹ * other`: `other` expressed in the frame of `self` (both in one parent frame).
    /// For consecutive base poses this is the increment in the base frame at the first.
    pub fn between(&self, other: &Self) -> Self {
        self.inverse() * *other
    }

    /// Applies the pose to a point given in its child frame, metres.
    pub fn transform_point(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        Vector2::new(c * p.x - s * p.y + self.x_m, s * p.x + c * p.y + self.y_m)
    }

    /// The translation as a vector, metres.
    pub fn translation(&self) -> Vector2<f64> {
        Vector2::new(self.x_m, self.y_m)
    }
}

impl Mul for Se2 {
    type Output = Se2;

    /// Composition `a_from_b * b_from_c = a_from_c`.
    #[allow(clippy::suspicious_arithmetic_impl)] // headings add under composition
    fn mul(self, rhs: Se2) -> Se2 {
        let p = self.transform_point(rhs.translation());
        Se2::new(p.x, p.y, self.yaw_rad + rhs.yaw_rad)
    }
}

/// Wraps an angle into `(-π, π]`, radians.
pub fn wrap_angle(angle_rad: f64) -> f64 {
    if !angle_rad.is_finite() {
        return angle_rad;
    }
    let mut a = angle_rad.rem_euclid(2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// The SE(2) distance used by state matching (paper eq. 6): the translation error and the
/// heading error folded into a length by a turning radius,
/// `sqrt(‖t_a − t_b‖² + (r · wrap(θ_a − θ_b))²)`, metres. Both poses are in one frame.
pub fn d_se2(a: &Se2, b: &Se2, turning_radius_m: f64) -> f64 {
    let dt = a.translation() - b.translation();
    let dyaw = wrap_angle(a.yaw_rad - b.yaw_rad) * turning_radius_m;
    (dt.norm_squared() + dyaw * dyaw).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert_relative_eq!(wrap_angle(3.0 * PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-3.0 * PI / 2.0), PI / 2.0, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn compose_and_inverse_round_trip() {
        let a = Se2::new(1.0, -2.0, 0.7);
        let b = Se2::new(-0.3, 0.5, -2.9);
        let id = a * a.inverse();
        assert_relative_eq!(id.x_m, 0.0, epsilon = 1e-12);
        assert_relative_eq!(id.y_m, 0.0, epsilon = 1e-12);
        assert_relative_eq!(id.yaw_rad, 0.0, epsilon = 1e-12);
        let back = a * a.between(&b);
        assert_relative_eq!(back.x_m, b.x_m, epsilon = 1e-12);
        assert_relative_eq!(back.y_m, b.y_m, epsilon = 1e-12);
        assert_relative_eq!(back.yaw_rad, b.yaw_rad, epsilon = 1e-12);
    }

    #[test]
    fn compose_closed_form() {
        // Turn left 90°, then step 1 m forward: we end at (0, 1) facing +y.
        let turned = Se2::new(0.0, 0.0, PI / 2.0);
        let step = Se2::new(1.0, 0.0, 0.0);
        let p = turned * step;
        assert_relative_eq!(p.x_m, 0.0, epsilon = 1e-12);
        assert_relative_eq!(p.y_m, 1.0, epsilon = 1e-12);
        assert_relative_eq!(p.yaw_rad, PI / 2.0, epsilon = 1e-12);
    }

    #[test]
    fn projection_takes_optical_axis_heading() {
        // A level camera looking along world +y: optical z → +y, image down (y) → -z, and
        // image right x = y × z = (0,0,-1) × (0,1,0) = (1,0,0).
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.0, 1.0, 0.0),
        ]);
        let pose = Isometry3::from_parts(
            Translation3::new(2.0, 3.0, 1.4),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        let se2 = Se2::from_camera_pose(&pose);
        assert_relative_eq!(se2.x_m, 2.0);
        assert_relative_eq!(se2.y_m, 3.0);
        assert_relative_eq!(se2.yaw_rad, PI / 2.0, epsilon = 1e-12);
        // Pitching the camera down by 30° keeps the heading.
        let pitched = pose * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.5);
        assert_relative_eq!(
            Se2::from_camera_pose(&pitched).yaw_rad,
            PI / 2.0,
            epsilon = 1e-12
        );
        // Looking straight down: heading from the image's down direction.
        let down = pose * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -PI / 2.0);
        assert_relative_eq!(
            Se2::from_camera_pose(&down).yaw_rad,
            PI / 2.0,
            epsilon = 1e-9
        );
    }

    #[test]
    fn d_se2_folds_heading_by_radius() {
        let a = Se2::new(0.0, 0.0, 0.0);
        let b = Se2::new(0.3, 0.4, 0.0);
        assert_relative_eq!(d_se2(&a, &b, 0.5), 0.5, epsilon = 1e-12);
        let c = Se2::new(0.0, 0.0, 1.0);
        assert_relative_eq!(d_se2(&a, &c, 0.5), 0.5, epsilon = 1e-12);
        // Across ±π the heading error is the short way round.
        let d = Se2::new(0.0, 0.0, PI - 0.1);
        let e = Se2::new(0.0, 0.0, -PI + 0.1);
        assert_relative_eq!(d_se2(&d, &e, 1.0), 0.2, epsilon = 1e-12);
    }
}
