//! The exponential moving average of a model's weights, used for evaluation and saved
//! (Diffusion Policy's `EMAModel`): after each optimiser step,
//! `ema ← decay · ema + (1 − decay) · weights`, with the warm-up decay of [`EmaConfig`].

use tch::nn::VarStore;

use crate::config::EmaConfig;

/// An EMA copy of a var store's trainable weights (same names, same device).
pub struct Ema {
    weights: VarStore,
    cfg: EmaConfig,
    step: u64,
}

impl Ema {
    /// An EMA starting at `model`'s current weights. `shadow` must hold the same variables
    /// (build the same network on it first).
    pub fn new(
        mut shadow: VarStore,
        model: &VarStore,
        cfg: &EmaConfig,
    ) -> Result<Self, tch::TchError> {
        shadow.copy(model)?;
        Ok(Self {
            weights: shadow,
            cfg: cfg.clone(),
            step: 0,
        })
    }

    /// Folds the model's current weights in; returns the decay used.
    pub fn update(&mut self, model: &VarStore) -> f64 {
        let decay = self.cfg.decay(self.step);
        self.step += 1;
        let src = model.variables();
        tch::no_grad(|| {
            for (name, mut dst) in self.weights.variables() {
                if let Some(w) = src.get(&name) {
                    dst.copy_(&(&dst * decay + w * (1.0 - decay)));
                }
            }
        });
        decay
    }

    /// The averaged weights.
    pub fn weights(&self) -> &VarStore {
        &self.weights
    }

    /// Updates so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Sets the update count (resuming a checkpoint), which drives the warm-up decay.
    pub fn set_steps(&mut self, steps: u64) {
        self.step = steps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, nn};

    #[test]
    fn averages_with_the_warm_up_decay() {
        let _rng = crate::torch_rng_lock();
        let model = VarStore::new(Device::Cpu);
        let w = model.root().var("w", &[2], nn::Init::Const(1.0));
        let shadow = VarStore::new(Device::Cpu);
        let _ = shadow.root().var("w", &[2], nn::Init::Const(0.0));
        let cfg = EmaConfig::default();
        let mut ema = Ema::new(shadow, &model, &cfg).unwrap();
        // First update: decay 0, the EMA takes the weights.
        let _ = tch::no_grad(|| w.shallow_clone().fill_(3.0));
        assert_eq!(ema.update(&model), 0.0);
        let get =
            |e: &Ema| Vec::<f32>::try_from(e.weights().variables()["w"].shallow_clone()).unwrap();
        assert_eq!(get(&ema), vec![3.0, 3.0]);
        // Second: decay 1 − 2^−0.75 ≈ 0.405 between 3 and 5.
        let _ = tch::no_grad(|| w.shallow_clone().fill_(5.0));
        let d = ema.update(&model);
        let want = (3.0 * d + 5.0 * (1.0 - d)) as f32;
        assert!((get(&ema)[0] - want).abs() < 1e-6);
        assert_eq!(ema.steps(), 2);
    }
}
