use nalgebra::{DMatrix, DVector, Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::{Error, Result, Trajectory};

/// A Savitzky-Golay smoother: a least-squares polynomial of `order` fitted over a sliding
/// window of `window` samples (odd), evaluated at the window centre. Near the ends the
/// polynomial fitted to the first (last) full window is evaluated at each edge sample, as
/// scipy's `savgol_filter(mode="interp")` does, so a polynomial of degree ≤ `order` passes
/// through unchanged everywhere. Samples are assumed evenly spaced.
#[derive(Debug, Clone, PartialEq)]
pub struct SavitzkyGolay {
    window: usize,
    order: usize,
    /// `coeffs[u]`: weights that evaluate the window's fit at offset `u - half` from its
    /// centre, `u` in `0..window`.
    coeffs: Vec<Vec<f64>>,
}

impl SavitzkyGolay {
    /// A smoother of odd `window` > `order` samples (the paper's is order 2).
    pub fn new(window: usize, order: usize) -> Result<Self> {
        if window.is_multiple_of(2) || window <= order {
            return Err(Error::BadSavgol { window, order });
        }
        let half = (window / 2) as f64;
        // Vandermonde matrix of the window offsets: a[i][j] = (i - half)^j.
        let a = DMatrix::from_fn(window, order + 1, |i, j| (i as f64 - half).powi(j as i32));
        let ata = a.transpose() * &a;
        let Some(ata_inv) = ata.try_inverse() else {
            return Err(Error::BadSavgol { window, order });
        };
        let fit = ata_inv * a.transpose(); // (order+1) x window: samples → polynomial coefficients
        let coeffs = (0..window)
            .map(|u| {
                let x = u as f64 - half;
                let basis = DVector::from_fn(order + 1, |j, _| x.powi(j as i32));
                (basis.transpose() * &fit).iter().copied().collect()
            })
            .collect();
        Ok(Self {
            window,
            order,
            coeffs,
        })
    }

    /// Window length, samples.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Polynomial order.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The centre weights (the classic convolution kernel), length `window`.
    pub fn centre_weights(&self) -> &[f64] {
        &self.coeffs[self.window / 2]
    }

    /// Smooths one evenly spaced scalar sequence. A sequence shorter than the window is
    /// smoothed with the longest odd window that fits (and an order below it); one of fewer
    /// than 3 samples is returned unchanged.
    pub fn smooth(&self, xs: &[f64]) -> Vec<f64> {
        let n = xs.len();
        if n < self.window {
            let w = if n.is_multiple_of(2) {
                n.saturating_sub(1)
            } else {
                n
            };
            if w < 3 {
                return xs.to_vec();
            }
            return match Self::new(w, self.order.min(w - 1)) {
                Ok(shorter) => shorter.smooth(xs),
                Err(_) => xs.to_vec(),
            };
        }
        let half = self.window / 2;
        (0..n)
            .map(|i| {
                let start = i.saturating_sub(half).min(n - self.window);
                let u = i - start;
                self.coeffs[u]
                    .iter()
                    .zip(&xs[start..start + self.window])
                    .map(|(c, x)| c * x)
                    .sum()
            })
            .collect()
    }

    /// Smooths a pose trajectory: positions component-wise; rotations component-wise on
    /// sign-continuous quaternions, renormalised. Stamps are kept; they are assumed evenly
    /// spaced (e.g. the 10 Hz grid).
    pub fn smooth_trajectory(&self, traj: &Trajectory) -> Trajectory {
        let poses = traj.poses();
        let columns = |f: &dyn Fn(&Isometry3<f64>) -> f64| {
            self.smooth(&poses.iter().map(f).collect::<Vec<_>>())
        };
        let x = columns(&|p| p.translation.vector.x);
        let y = columns(&|p| p.translation.vector.y);
        let z = columns(&|p| p.translation.vector.z);
        let quats = traj.continuous_quaternions();
        let q: Vec<Vec<f64>> = (0..4)
            .map(|k| self.smooth(&quats.iter().map(|q| q[k]).collect::<Vec<_>>()))
            .collect();
        traj.map({
            let mut i = 0;
            move |_, original| {
                let raw = Quaternion::new(q[0][i], q[1][i], q[2][i], q[3][i]);
                let rotation = if raw.norm() > 1e-9 {
                    UnitQuaternion::from_quaternion(raw)
                } else {
                    original.rotation
                };
                let pose = Isometry3::from_parts(Translation3::new(x[i], y[i], z[i]), rotation);
                i += 1;
                pose
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    #[test]
    fn classic_kernel_window5_order2() {
        let sg = SavitzkyGolay::new(5, 2).unwrap();
        let expect = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|c| c / 35.0);
        for (c, e) in sg.centre_weights().iter().zip(expect) {
            assert_relative_eq!(*c, e, epsilon = 1e-12);
        }
        let sg7 = SavitzkyGolay::new(7, 2).unwrap();
        let expect7 = [-2.0, 3.0, 6.0, 7.0, 6.0, 3.0, -2.0].map(|c| c / 21.0);
        for (c, e) in sg7.centre_weights().iter().zip(expect7) {
            assert_relative_eq!(*c, e, epsilon = 1e-12);
        }
    }

    #[test]
    fn quadratics_pass_through_including_edges() {
        for window in [3, 5, 9, 11] {
            let sg = SavitzkyGolay::new(window, 2).unwrap();
            let xs: Vec<f64> = (0..20)
                .map(|i| 0.5 * (i as f64).powi(2) - 3.0 * i as f64 + 1.0)
                .collect();
            for (a, b) in sg.smooth(&xs).iter().zip(&xs) {
                assert_relative_eq!(a, b, epsilon = 1e-9);
            }
        }
    }

    #[test]
    fn reduces_noise() {
        let sg = SavitzkyGolay::new(9, 2).unwrap();
        // A deterministic ±1 alternation on a line: the fit removes most of it.
        let xs: Vec<f64> = (0..50)
            .map(|i| i as f64 * 0.1 + if i % 2 == 0 { 0.05 } else { -0.05 })
            .collect();
        let ys = sg.smooth(&xs);
        let err: f64 = ys
            .iter()
            .enumerate()
            .skip(5)
            .take(40)
            .map(|(i, y)| (y - i as f64 * 0.1).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.01, "residual {err}");
    }

    #[test]
    fn rejects_even_or_short_windows_and_handles_short_input() {
        assert!(SavitzkyGolay::new(4, 2).is_err());
        assert!(SavitzkyGolay::new(3, 3).is_err());
        let sg = SavitzkyGolay::new(11, 2).unwrap();
        let xs = [1.0, 2.0, 3.0, 4.0];
        for (a, b) in sg.smooth(&xs).iter().zip(&xs) {
            assert_relative_eq!(a, b, epsilon = 1e-12);
        }
        assert_eq!(sg.smooth(&[1.0, 5.0]), vec![1.0, 5.0]);
    }

    #[test]
    fn smooths_trajectory_and_keeps_unit_rotations() {
        let stamps: Vec<i64> = (0..30).map(|i| i * 100_000_000).collect();
        let poses = (0..30)
            .map(|i| {
                let wobble = if i % 2 == 0 { 0.01 } else { -0.01 };
                let q =
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05 * i as f64 + wobble);
                // Flip every third quaternion's sign: it is the same rotation.
                let q = if i % 3 == 0 {
                    UnitQuaternion::new_unchecked(-q.into_inner())
                } else {
                    q
                };
                Isometry3::from_parts(Translation3::new(i as f64 * 0.1, 0.0, wobble), q)
            })
            .collect();
        let traj = Trajectory::new(stamps, poses).unwrap();
        let smooth = SavitzkyGolay::new(7, 2).unwrap().smooth_trajectory(&traj);
        for (i, p) in smooth.poses().iter().enumerate().skip(4).take(20) {
            assert_relative_eq!(p.rotation.angle(), 0.05 * i as f64, epsilon = 3e-3);
            assert_relative_eq!(p.translation.vector.z, 0.0, epsilon = 3e-3);
            assert_relative_eq!(p.rotation.norm(), 1.0, epsilon = 1e-12);
        }
    }
}
