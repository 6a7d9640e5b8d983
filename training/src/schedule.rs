//! The diffusion schedule (paper §IV-B): `K` steps of squaredcos_cap_v2 betas (the
//! "cosine-squared ᾱ" of Nichol & Dhariwal, capped at β = 0.999), ε-prediction, and DDIM
//! sampling with η = 0 on a subset of the steps, the final ᾱ set to one — as Diffusion
//! Policy's DDPM/DDIM schedulers configure them.

use serde::{Deserialize, Serialize};

/// Schedule settings. Defaults: the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Training diffusion steps `K`. Default 100.
    pub train_steps: usize,
    /// DDIM steps at inference. Default 10.
    pub inference_steps: usize,
    /// Largest β. Default 0.999.
    pub max_beta: f64,
    /// Clip the predicted clean sample to `[-1, 1]` (the normalised action range). Default true.
    pub clip_sample: bool,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            train_steps: 100,
            inference_steps: 10,
            max_beta: 0.999,
            clip_sample: true,
        }
    }
}

/// The noise schedule: `β_k`, `ᾱ_k = Π_{i ≤ k} (1 − β_i)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// `β_k`, k in `0..K`.
    pub betas: Vec<f64>,
    /// `ᾱ_k`.
    pub alphas_cumprod: Vec<f64>,
    cfg: ScheduleConfig,
}

/// `ᾱ(t)` of the cosine schedule, `t ∈ [0, 1]`.
fn alpha_bar(t: f64) -> f64 {
    ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
        .cos()
        .powi(2)
}

impl Schedule {
    /// The squaredcos_cap_v2 schedule of `cfg.train_steps` steps.
    pub fn new(cfg: &ScheduleConfig) -> Self {
        let k = cfg.train_steps.max(1);
        let betas: Vec<f64> = (0..k)
            .map(|i| {
                let (t1, t2) = (i as f64 / k as f64, (i + 1) as f64 / k as f64);
                (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(cfg.max_beta)
            })
            .collect();
        let mut p = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                p *= 1.0 - b;
                p
            })
            .collect();
        Self {
            betas,
            alphas_cumprod,
            cfg: cfg.clone(),
        }
    }

    /// `K`.
    pub fn train_steps(&self) -> usize {
        self.betas.len()
    }

    /// The forward process's coefficients at step `k`: `a^k = sqrt(ᾱ_k) a^0 + sqrt(1 − ᾱ_k) ε`.
    pub fn add_noise_coefficients(&self, k: usize) -> (f64, f64) {
        let a = self.alphas_cumprod[k.min(self.train_steps() - 1)];
        (a.sqrt(), (1.0 - a).sqrt())
    }

    /// How much an error in the predicted noise at step `k` moves the predicted clean
    /// sample: `x̂₀ = (x_k − √(1 − ᾱ_k) ε) / √ᾱ_k`, so `√((1 − ᾱ_k) / ᾱ_k)` (7.1 at the
    /// default schedule's first DDIM step, k = 90; 3.3 at k = 80; below 1 from k = 40).
    pub fn eps_to_x0_gain(&self, k: usize) -> f64 {
        let a = self.alphas_cumprod[k.min(self.train_steps() - 1)];
        ((1.0 - a) / a).sqrt()
    }

    /// The DDIM timesteps, descending: `K/S · (S−1, …, 1, 0)` for `S` inference steps.
    pub fn ddim_timesteps(&self) -> Vec<usize> {
        let s = self.cfg.inference_steps.clamp(1, self.train_steps());
        let ratio = self.train_steps() / s;
        (0..s).rev().map(|i| i * ratio).collect()
    }

    /// One DDIM update (η = 0) of a sample `x_k` given the predicted noise `eps` at step
    /// `k`, towards `prev` (`None`: the final step, ᾱ = 1). Returns `x_prev`. The predicted
    /// clean sample is clipped to `[-1, 1]` when the schedule says so, and the noise
    /// re-derived from it, as diffusers' DDIM does.
    pub fn ddim_step(&self, x: &[f64], eps: &[f64], k: usize, prev: Option<usize>) -> Vec<f64> {
        let a = self.alphas_cumprod[k];
        let a_prev = prev.map_or(1.0, |p| self.alphas_cumprod[p]);
        x.iter()
            .zip(eps)
            .map(|(&xk, &e)| {
                let mut x0 = (xk - (1.0 - a).sqrt() * e) / a.sqrt();
                let mut e = e;
                if self.cfg.clip_sample {
                    x0 = x0.clamp(-1.0, 1.0);
                    e = (xk - a.sqrt() * x0) / (1.0 - a).sqrt();
                }
                a_prev.sqrt() * x0 + (1.0 - a_prev).sqrt() * e
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn squaredcos_cap_v2_known_values() {
        let s = Schedule::new(&ScheduleConfig::default());
        assert_eq!(s.train_steps(), 100);
        // Reference values from the formula of diffusers' betas_for_alpha_bar(cosine).
        assert_relative_eq!(s.betas[0], 0.000_631_281_598_341_693_1, epsilon = 1e-15);
        assert_relative_eq!(s.betas[49], 0.030_593_124_281_670_048, epsilon = 1e-14);
        assert_relative_eq!(s.betas[98], 0.749_939_280_384_662_7, epsilon = 1e-12);
        assert_eq!(s.betas[99], 0.999); // capped
        assert_relative_eq!(
            s.alphas_cumprod[49],
            0.493_843_590_440_637_75,
            epsilon = 1e-12
        );
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn the_first_ddim_steps_amplify_noise_errors_most() {
        let s = Schedule::new(&ScheduleConfig::default());
        let gains: Vec<f64> = s
            .ddim_timesteps()
            .iter()
            .map(|&k| s.eps_to_x0_gain(k))
            .collect();
        assert!(gains.windows(2).all(|w| w[1] < w[0]), "{gains:?}");
        assert!(
            (gains[0] - 7.1).abs() < 0.1 && (gains[1] - 3.3).abs() < 0.1,
            "{gains:?}"
        );
        assert!(gains[5] < 1.0, "{gains:?}");
    }

    #[test]
    fn ddim_timesteps_are_evenly_spaced_and_descending() {
        let s = Schedule::new(&ScheduleConfig::default());
        assert_eq!(
            s.ddim_timesteps(),
            vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
        );
        let one = Schedule::new(&ScheduleConfig {
            inference_steps: 1,
            ..Default::default()
        });
        assert_eq!(one.ddim_timesteps(), vec![0]);
    }

    #[test]
    fn ddim_with_the_true_noise_recovers_the_sample() {
        // With an oracle ε (the noise that made x_k from x0), every DDIM step lands exactly on
        // the forward process at the previous step, and the last one on x0.
        let s = Schedule::new(&ScheduleConfig::default());
        let x0 = [0.3, -0.7, 0.95, 0.0];
        let noise = [1.2, -0.4, 0.8, -2.0];
        let steps = s.ddim_timesteps();
        let (ca, cb) = s.add_noise_coefficients(steps[0]);
        let mut x: Vec<f64> = x0
            .iter()
            .zip(&noise)
            .map(|(a, e)| ca * a + cb * e)
            .collect();
        for (i, &k) in steps.iter().enumerate() {
            let (ca, cb) = s.add_noise_coefficients(k);
            let eps: Vec<f64> = x
                .iter()
                .zip(&x0)
                .map(|(xk, a)| (xk - ca * a) / cb)
                .collect();
            let prev = steps.get(i + 1).copied();
            x = s.ddim_step(&x, &eps, k, prev);
            if let Some(p) = prev {
                let (pa, pb) = s.add_noise_coefficients(p);
                for ((xv, a), e) in x.iter().zip(&x0).zip(&noise) {
                    assert_relative_eq!(*xv, pa * a + pb * e, epsilon = 1e-9);
                }
            }
        }
        for (a, b) in x.iter().zip(&x0) {
            assert_relative_eq!(a, b, epsilon = 1e-9);
        }
    }

    #[test]
    fn clipping_bounds_the_predicted_sample() {
        let s = Schedule::new(&ScheduleConfig::default());
        // A wild ε at the last step would predict x0 far outside [-1, 1]: clipped.
        let out = s.ddim_step(&[0.5], &[-50.0], 0, None);
        assert!(out[0] <= 1.0 + 1e-12);
    }
}
