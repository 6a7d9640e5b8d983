use crate::{Se2, wrap_angle};

/// One step of a planar path split into what a differential drive can follow and what it
/// cannot (paper eq. 5): forward speed `v = ẋ cos θ + ẏ sin θ`, yaw rate `ω = θ̇`, and the
/// lateral speed `v⊥ = −ẋ sin θ + ẏ cos θ` it drops. Derivatives are the step's finite
/// differences, with `θ` at the step's midpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleStep {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Lateral speed (dropped), m/s.
    pub lateral_mps: f64,
}

impl UnicycleStep {
    /// The step from `a` to `b` taken in `dt_s` seconds (poses in one frame).
    pub fn between(a: &Se2, b: &Se2, dt_s: f64) -> Self {
        let dtheta = wrap_angle(b.yaw_rad - a.yaw_rad);
        let mid = a.yaw_rad + dtheta / 2.0;
        let (s, c) = mid.sin_cos();
        let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
        Self {
            v_mps: (dx * c + dy * s) / dt_s,
            omega_radps: dtheta / dt_s,
            lateral_mps: (-dx * s + dy * c) / dt_s,
        }
    }

    /// Where a unicycle starting at `from` ends after `dt_s` at this step's `v` and `ω`
    /// (the midpoint rule, exact for the heading and second order for the position).
    pub fn integrate(&self, from: &Se2, dt_s: f64) -> Se2 {
        let mid = from.yaw_rad + self.omega_radps * dt_s / 2.0;
        Se2::new(
            from.x_m + self.v_mps * dt_s * mid.cos(),
            from.y_m + self.v_mps * dt_s * mid.sin(),
            from.yaw_rad + self.omega_radps * dt_s,
        )
    }
}

/// Projects a planar path sampled every `dt_s` onto the motions a differential drive can make:
/// the forward speed and yaw rate of every step are kept, the lateral speed is dropped, and the
/// path is re-integrated from its first pose. Returns the projected path and each step's
/// lateral speed (m/s), for checking what was dropped.
pub fn project_nonholonomic(path: &[Se2], dt_s: f64) -> (Vec<Se2>, Vec<f64>) {
    let Some(first) = path.first() else {
        return (Vec::new(), Vec::new());
    };
    let mut out = Vec::with_capacity(path.len());
    let mut lateral = Vec::with_capacity(path.len().saturating_sub(1));
    out.push(*first);
    for w in path.windows(2) {
        let step = UnicycleStep::between(&w[0], &w[1], dt_s);
        lateral.push(step.lateral_mps);
        let last = out[out.len() - 1];
        out.push(step.integrate(&last, dt_s));
    }
    (out, lateral)
}

/// The lateral speed `v⊥` of every step of a planar path sampled every `dt_s`, m/s: the one
/// definition ([`UnicycleStep::between`]) that the labels' projection drops and the sessions'
/// quality metric bounds.
pub fn lateral_speeds_mps(path: &[Se2], dt_s: f64) -> Vec<f64> {
    path.windows(2)
        .map(|w| UnicycleStep::between(&w[0], &w[1], dt_s).lateral_mps)
        .collect()
}

/// The 0.99-quantile of `|v⊥|` over lateral speeds, m/s (the paper expects under 0.03 for
/// forward, backward and turn-in-place gaits); `None` for no finite speed.
pub fn lateral_speed_q99_mps(lateral_mps: &[f64]) -> Option<f64> {
    let abs: Vec<f64> = lateral_mps.iter().map(|v| v.abs()).collect();
    crate::quantile(&abs, 0.99)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_feasible_path_is_unchanged() {
        // Forward along a circle of radius 2 m at 0.4 m/s: exactly unicycle-feasible.
        let dt = 0.1;
        let path: Vec<Se2> = (0..50)
            .map(|k| {
                let th = 0.2 * k as f64 * dt; // ω = 0.2 rad/s, v = 0.4 m/s → r = 2
                Se2::new(2.0 * th.sin(), 2.0 * (1.0 - th.cos()), th)
            })
            .collect();
        let (proj, lateral) = project_nonholonomic(&path, dt);
        for (a, b) in proj.iter().zip(&path) {
            assert_relative_eq!(a.x_m, b.x_m, epsilon = 1e-6);
            assert_relative_eq!(a.y_m, b.y_m, epsilon = 1e-6);
            assert_relative_eq!(a.yaw_rad, b.yaw_rad, epsilon = 1e-12);
        }
        assert!(lateral.iter().all(|v| v.abs() < 1e-9));
    }

    #[test]
    fn sideways_motion_is_dropped_and_measured() {
        // Facing +x, drifting +y at 3 cm/s while walking at 0.5 m/s.
        let dt = 0.1;
        let path: Vec<Se2> = (0..11)
            .map(|k| Se2::new(0.05 * k as f64, 0.003 * k as f64, 0.0))
            .collect();
        let (proj, lateral) = project_nonholonomic(&path, dt);
        assert!(lateral.iter().all(|v| (v - 0.03).abs() < 1e-12));
        assert_relative_eq!(proj[10].x_m, 0.5, epsilon = 1e-12);
        assert_relative_eq!(proj[10].y_m, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn turning_in_place_keeps_the_turn() {
        let dt = 0.1;
        let path: Vec<Se2> = (0..20)
            .map(|k| Se2::new(1.0, 1.0, 0.15 * k as f64))
            .collect();
        let (proj, lateral) = project_nonholonomic(&path, dt);
        assert_relative_eq!(proj[19].yaw_rad, path[19].yaw_rad, epsilon = 1e-12);
        assert_relative_eq!(proj[19].x_m, 1.0, epsilon = 1e-12);
        assert!(lateral.iter().all(|v| v.abs() < 1e-12));
    }
}
