//! The latency-budget mode: given the time a chunk may take on this machine, pick the most
//! faithful inference setting that fits — the number format of the weights
//! ([`Precision`]) and the DDIM step count — by measuring each candidate warm, in order of
//! fidelity, and stopping at the first whose median fits.
//!
//! The candidates, most faithful first: f32, mixed and int8 at the run's own step count,
//! then int8 with fewer steps (8, 6, 5, 4, 3, 2 of the default 10). What a choice costs is
//! reported as its chunk's largest deviation from the f32 chunk at the run's steps (same
//! input and noise); `mumi eval offline` with the same `--budget-ms` gives the action error
//! against the labels.

use std::time::Instant;

use serde::Serialize;

use crate::bench::Probe;
use crate::error::Error;
use crate::inference::{Policy, Precision};
use crate::net::Net;

/// One setting measured against a budget.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetTry {
    /// The weights' number format.
    pub precision: Precision,
    /// DDIM steps per chunk.
    pub inference_steps: usize,
    /// Median time of the network (encoder on both images and every DDIM step) over the
    /// timed calls, ms.
    pub p50_ms: f64,
    /// Largest |chunk − f32 chunk at the run's steps| of the normalised chunk (range
    /// `[-1, 1]`), same input and noise.
    pub max_abs_diff_vs_f32: f64,
}

/// What a budget picked, and everything it measured on the way.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetReport {
    /// The budget, ms.
    pub budget_ms: f64,
    /// Every setting measured, in the order tried; the last is the one chosen.
    pub tried: Vec<BudgetTry>,
}

impl BudgetReport {
    /// The chosen setting.
    pub fn chosen(&self) -> Option<&BudgetTry> {
        self.tried.last()
    }
}

/// The settings a budget tries for a policy sampling `steps` DDIM steps, most faithful first.
pub fn candidates(steps: usize) -> Vec<(Precision, usize)> {
    let mut out = vec![
        (Precision::F32, steps),
        (Precision::Mixed, steps),
        (Precision::Int8, steps),
    ];
    out.extend(
        [8, 6, 5, 4, 3, 2]
            .into_iter()
            .map(|tenths| (tenths * steps).div_ceil(10))
            .filter(|&s| s >= 1 && s < steps)
            .map(|s| (Precision::Int8, s)),
    );
    out.dedup();
    out
}

/// The most faithful setting of `policy`'s weights (loaded in f32) whose network median over
/// `iters` warm calls fits `budget_ms`, and the report of what was measured. An ACT policy
/// (one pass, no DDIM steps) tries its precisions only. None fitting is an error naming the
/// fastest time measured.
pub fn fit_budget(
    policy: &Policy,
    budget_ms: f64,
    iters: usize,
) -> Result<(Policy, BudgetReport), Error> {
    if !(budget_ms.is_finite() && budget_ms > 0.0) {
        return Err(Error::Budget {
            budget_ms,
            reason: "must be a positive number of ms".into(),
        });
    }
    let reference = policy.converted(Precision::F32)?;
    let steps = reference.config().policy.schedule.inference_steps;
    let probe = Probe::new(&reference, 13);
    let chunk = |p: &Policy| probe.chunk(p);
    let want = chunk(&reference);
    let settings = match reference.network() {
        Net::Diffusion(_) => candidates(steps),
        Net::Act(_) => vec![(Precision::F32, steps), (Precision::Mixed, steps)],
    };
    let mut report = BudgetReport {
        budget_ms,
        tried: Vec::new(),
    };
    for (precision, k) in settings {
        let p = reference.converted(precision)?;
        let p = if k == steps {
            p
        } else {
            p.with_inference_steps(k)?
        };
        let mut ms = Vec::with_capacity(iters.max(1));
        for _ in 0..iters.max(1) {
            let t = Instant::now();
            let _ = chunk(&p);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let p50_ms = mumi_kinematics::quantile(&ms, 0.5).unwrap_or(f64::INFINITY);
        report.tried.push(BudgetTry {
            precision,
            inference_steps: k,
            p50_ms,
            max_abs_diff_vs_f32: (chunk(&p) - &want).abs().max().double_value(&[]),
        });
        if p50_ms <= budget_ms {
            return Ok((p, report));
        }
    }
    let fastest = report
        .tried
        .iter()
        .map(|t| t.p50_ms)
        .fold(f64::INFINITY, f64::min);
    Err(Error::Budget {
        budget_ms,
        reason: format!(
            "no setting fits: the fastest measured ({} tried) took {fastest:.1} ms",
            report.tried.len()
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::unit_stats;
    use crate::config::Preset;
    use tch::Device;

    #[test]
    fn candidates_go_from_most_to_least_faithful() {
        let c = candidates(10);
        assert_eq!(c[0], (Precision::F32, 10));
        assert_eq!(c[2], (Precision::Int8, 10));
        let steps: Vec<usize> = c[2..].iter().map(|&(_, s)| s).collect();
        assert_eq!(steps, vec![10, 8, 6, 5, 4, 3, 2]);
        assert_eq!(candidates(1).len(), 3);
    }

    /// A generous budget keeps f32 at the run's steps (no deviation); an impossible one is
    /// refused with the fastest time measured; a bad number is refused.
    #[test]
    fn a_budget_picks_the_most_faithful_setting_that_fits() {
        let _rng = crate::torch_rng_lock();
        let cfg = Preset::Tiny.config();
        let p = Policy::untrained(&cfg, unit_stats(), Device::Cpu, Precision::F32);
        let (chosen, report) = fit_budget(&p, 1e6, 2).unwrap();
        assert_eq!(chosen.precision(), Precision::F32);
        assert_eq!(report.tried.len(), 1);
        assert_eq!(report.chosen().map(|t| t.max_abs_diff_vs_f32), Some(0.0));
        let e = fit_budget(&p, 1e-6, 1).err().map(|e| e.to_string());
        assert!(e.as_deref().is_some_and(|e| e.contains("fastest")), "{e:?}");
        assert!(fit_budget(&p, -5.0, 1).is_err());
    }
}
