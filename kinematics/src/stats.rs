//! The one quantile every stage reports (ingest's VIO sigma p95 and lateral-speed q99,
//! labeling's dropped lateral speed, deploy's period jitter, the policy benchmark's p50/p95).

/// The `q`-quantile (`q` in `[0, 1]`) of the finite values among `values`, interpolated
/// linearly between the two nearest order statistics (NumPy's default, Hyndman–Fan type 7);
/// `None` when no value is finite.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_order_statistics_and_skips_non_finite_values() {
        let v = [4.0, f64::NAN, 1.0, 3.0, 2.0, f64::INFINITY];
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 1.0), Some(4.0));
        assert_eq!(quantile(&v, 0.5), Some(2.5));
        assert!((quantile(&v, 0.99).unwrap() - 3.97).abs() < 1e-12);
        assert_eq!(quantile(&[7.0], 0.3), Some(7.0));
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile(&[f64::NAN], 0.5), None);
    }
}
