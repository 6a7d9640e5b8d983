use nalgebra::{Quaternion, UnitQuaternion};

use crate::{Error, Result};

/// The geodesic distance on SO(3), `‖log(a⁻¹ b)‖`, radians in `[0, π]`.
pub fn d_so3(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// The same rotation with the scalar part `w >= 0` (the hemisphere convention that removes
/// the double cover of rotation increments).
pub fn hemisphere(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        q
    }
}

/// A quaternion as stored: `[w, x, y, z]`.
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// A stored `[w, x, y, z]` quaternion as a rotation, normalised. Fails on a zero or
/// non-finite norm.
pub fn quat_from_wxyz(wxyz: [f64; 4]) -> Result<UnitQuaternion<f64>> {
    let [w, x, y, z] = wxyz;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !norm.is_finite() || norm < 1e-9 {
        return Err(Error::DegenerateQuaternion { w, x, y, z });
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;
    use std::f64::consts::PI;

    #[test]
    fn geodesic_distance_known_values() {
        let a = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let b = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0);
        assert_relative_eq!(d_so3(&a, &b), 0.7, epsilon = 1e-12);
        // The double cover does not matter.
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        assert_relative_eq!(d_so3(&a, &neg), 0.7, epsilon = 1e-12);
        // Half a turn is the largest distance.
        let c = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        assert_relative_eq!(d_so3(&UnitQuaternion::identity(), &c), PI, epsilon = 1e-9);
        // Symmetric, about any axis.
        let d = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.4);
        assert_relative_eq!(d_so3(&d, &a), d_so3(&a, &d), epsilon = 1e-12);
    }

    #[test]
    fn hemisphere_flips_negative_scalar() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        let h = hemisphere(neg);
        assert!(h.w >= 0.0);
        assert_relative_eq!(h.into_inner(), q.into_inner(), epsilon = 1e-15);
        assert_eq!(hemisphere(q), q);
    }

    #[test]
    fn wxyz_round_trip_and_degenerate() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let back = quat_from_wxyz(quat_to_wxyz(&q)).unwrap();
        assert_relative_eq!(back.into_inner(), q.into_inner(), epsilon = 1e-15);
        assert!(quat_from_wxyz([0.0; 4]).is_err());
        assert!(quat_from_wxyz([f64::NAN, 0.0, 0.0, 1.0]).is_err());
        // Unnormalised input is normalised.
        let n = quat_from_wxyz([2.0, 0.0, 0.0, 0.0]).unwrap();
        assert_relative_eq!(n.w, 1.0);
    }
}
