//! The training loop (paper §V-A): AdamW with linear warm-up then cosine learning rate, an EMA
//! of the weights, random crops, a checkpoint after every epoch.
//!
//! Reproducible by construction: the sampling order of epoch `e` and the crops of step `s`
//! come from ChaCha streams of `(seed, e)` and `(seed, s)`, and libtorch's generator is
//! re-seeded from `(seed, s)` before every step, so a run resumed from a checkpoint takes the
//! very steps an uninterrupted one would, and two runs of one snapshot and seed on the same
//! CPU give bit-identical weights. AdamW is written out here (not libtorch's) so that its
//! moments are plain tensors saved with the checkpoint.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor, nn};

use crate::batch::{BatchTensors, seed_of};
use crate::config::TrainConfig;
use crate::dataset::{Dataset, Split};
use crate::ema::Ema;
use crate::error::Error;
use crate::eval::{OfflineMetrics, evaluate};
use crate::net::{Net, network};
use crate::run::{
    EpochMetrics, MODEL_FILE, Progress, RunInfo, STATE_FILE, TRAINING_VERSION, stale_states,
    stale_temporaries, state_file, tmp_path,
};

/// How a run is driven (not part of its result).
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Where tensors live.
    pub device: Device,
    /// Continue the checkpoint in the run folder instead of starting one.
    pub resume: bool,
    /// Validation samples used for the per-epoch loss and the final offline evaluation
    /// (evenly spaced over the validation sessions). Default 256.
    pub eval_samples: usize,
    /// Stop after this many epochs in this call (the run's schedule stays the config's);
    /// `None`: train to the end. For checkpoint tests and time-boxed sessions.
    pub stop_after_epochs: Option<usize>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            device: Device::Cpu,
            resume: false,
            eval_samples: 256,
            stop_after_epochs: None,
        }
    }
}

/// What the loop reports as it goes.
#[derive(Debug, Clone)]
pub enum Event {
    /// After every optimiser step.
    Step {
        /// Epoch, from 0.
        epoch: usize,
        /// Steps done so far (this one included).
        step: u64,
        /// Steps of the whole run.
        total: u64,
        /// This step's loss.
        loss: f64,
        /// This step's learning rate.
        lr: f64,
        /// Training samples per second over the epoch so far.
        samples_per_s: f64,
    },
    /// After every epoch, with the EMA's validation loss.
    Epoch(EpochMetrics),
    /// After every epoch: DDIM chunks of the EMA weights beside their labels for a few
    /// validation (or training) samples, denormalised and decoded to hand positions, m, in
    /// the hand's parent frame.
    Chunks {
        /// Epoch, from 0.
        epoch: usize,
        /// Per sample: sampled hand positions along the chunk.
        sampled: Vec<Vec<[f64; 3]>>,
        /// Per sample: labelled hand positions (valid steps).
        label: Vec<Vec<[f64; 3]>>,
    },
    /// The final offline evaluation.
    Offline(OfflineMetrics),
}

const ORDER: u64 = 1;
const CROPS: u64 = 2;
const TORCH: u64 = 3;
const EVAL: u64 = 4;
const DROPOUT: u64 = 5;
const STATE_DROPOUT: u64 = 6;

/// `rows` (a batch's normalised `s_t` or `Δs_{t-1}`, one row per sample) with the rows of a
/// `share` of the samples zeroed, each drawn from `rng` (see
/// [`TrainConfig::delta_state_dropout`] and [`TrainConfig::state_dropout`]).
fn drop_rows(rows: &Tensor, share: f64, rng: &mut impl Rng) -> Tensor {
    let n = rows.size().first().copied().unwrap_or(0);
    let keep: Vec<f32> = (0..n)
        .map(|_| if rng.random_bool(share) { 0.0 } else { 1.0 })
        .collect();
    let keep = Tensor::from_slice(&keep)
        .to_device(rows.device())
        .view([n, 1]);
    rows * keep
}

/// The batch `b` with `cfg`'s dropouts of step `step` applied: first `Δs_{t-1}` alone
/// (`delta_state_dropout`, stream `DROPOUT`), then `s_t` and `Δs_{t-1}` together
/// (`state_dropout`, stream `STATE_DROPOUT`), each only when its share is positive, so a
/// run without one draws the other's samples as before.
fn apply_dropouts(b: &mut BatchTensors, cfg: &TrainConfig, step: u64) {
    if cfg.delta_state_dropout > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed_of(cfg.seed, DROPOUT, step));
        b.delta_state = drop_rows(&b.delta_state, cfg.delta_state_dropout, &mut rng);
    }
    if cfg.state_dropout > 0.0 {
        let n = b.state.size().first().copied().unwrap_or(0);
        let mut rng = ChaCha8Rng::seed_from_u64(seed_of(cfg.seed, STATE_DROPOUT, step));
        let keep = drop_rows(
            &Tensor::ones([n, 1], (Kind::Float, b.state.device())),
            cfg.state_dropout,
            &mut rng,
        );
        b.state = &b.state * &keep;
        b.delta_state = &b.delta_state * &keep;
    }
}

/// AdamW (decoupled weight decay) over named parameters in a fixed (sorted) order.
struct AdamW {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    betas: [f64; 2],
    weight_decay: f64,
    steps: u64,
}

const ADAM_EPS: f64 = 1e-8;

impl AdamW {
    fn new(vs: &nn::VarStore, cfg: &TrainConfig) -> Self {
        let params: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .collect::<BTreeMap<_, _>>()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        let zeros = |p: &[(String, Tensor)]| p.iter().map(|(_, t)| t.zeros_like()).collect();
        Self {
            m: zeros(&params),
            v: zeros(&params),
            params,
            betas: cfg.betas,
            weight_decay: cfg.weight_decay,
            steps: 0,
        }
    }

    fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    fn step(&mut self, lr: f64) {
        self.steps += 1;
        let [b1, b2] = self.betas;
        let bc1 = 1.0 - b1.powi(self.steps as i32);
        let bc2 = 1.0 - b2.powi(self.steps as i32);
        tch::no_grad(|| {
            for (((_, p), m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let _ = p.g_mul_scalar_(1.0 - lr * self.weight_decay);
                let _ = m.g_mul_scalar_(b1).g_add_(&(&g * (1.0 - b1)));
                let _ = v.g_mul_scalar_(b2).g_add_(&(g.square() * (1.0 - b2)));
                let denom = (v.sqrt() / bc2.sqrt()).g_add_scalar(ADAM_EPS);
                let _ = p.g_sub_(&(&*m / denom * (lr / bc1)));
            }
        });
    }

    fn named_state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (((name, _), m), v) in self.params.iter().zip(&self.m).zip(&self.v) {
            out.push((format!("adam_m/{name}"), m.shallow_clone()));
            out.push((format!("adam_v/{name}"), v.shallow_clone()));
        }
        out
    }
}

/// The checkpoint: raw weights, EMA weights, AdamW moments and step counts.
fn save_state(run: &Path, vs: &nn::VarStore, ema: &Ema, opt: &AdamW) -> Result<(), Error> {
    let mut named: Vec<(String, Tensor)> = Vec::new();
    for (name, t) in vs.variables() {
        named.push((format!("model/{name}"), t));
    }
    for (name, t) in ema.weights().variables() {
        named.push((format!("ema/{name}"), t));
    }
    named.extend(opt.named_state());
    named.push((
        "steps".into(),
        Tensor::from_slice(&[opt.steps as i64, ema.steps() as i64]),
    ));
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let path = run.join(state_file(opt.steps));
    let tmp = tmp_path(&path);
    Tensor::write_safetensors(&named, &tmp).map_err(Error::torch(format!("writing {tmp:?}")))?;
    std::fs::rename(&tmp, &path).map_err(|source| Error::Io { source, path })?;
    // The EMA weights in name order: same weights, same bytes.
    let model = run.join(MODEL_FILE);
    let tmp = tmp_path(&model);
    let weights: BTreeMap<String, Tensor> = ema.weights().variables().into_iter().collect();
    let weights: Vec<(String, Tensor)> = weights.into_iter().collect();
    Tensor::write_safetensors(&weights, &tmp).map_err(Error::torch(format!("writing {tmp:?}")))?;
    std::fs::rename(&tmp, &model).map_err(|source| Error::Io {
        source,
        path: model,
    })
}

/// The checkpoint `run.json` names (`steps` optimiser steps), or the legacy single file of runs
/// from before per-step checkpoints.
fn state_path(run: &Path, steps: u64) -> PathBuf {
    let path = run.join(state_file(steps));
    if path.exists() {
        path
    } else {
        run.join(STATE_FILE)
    }
}

fn load_state(path: &Path, vs: &nn::VarStore, ema: &mut Ema, opt: &mut AdamW) -> Result<(), Error> {
    let path = path.to_path_buf();
    let named: BTreeMap<String, Tensor> = Tensor::read_safetensors(&path)
        .map_err(Error::torch(format!("reading {path:?}")))?
        .into_iter()
        .collect();
    let missing = |name: &str| Error::Run {
        path: path.clone(),
        reason: format!("no tensor {name:?} (the checkpoint is of another network)"),
    };
    let copy = |dst: &Tensor, name: &str| -> Result<(), Error> {
        let src = named.get(name).ok_or_else(|| missing(name))?;
        if src.size() != dst.size() {
            return Err(Error::Run {
                path: path.clone(),
                reason: format!(
                    "{name:?} is {:?}, the network's is {:?}",
                    src.size(),
                    dst.size()
                ),
            });
        }
        tch::no_grad(|| dst.shallow_clone().copy_(src));
        Ok(())
    };
    for (name, t) in vs.variables() {
        copy(&t, &format!("model/{name}"))?;
    }
    for (name, t) in ema.weights().variables() {
        copy(&t, &format!("ema/{name}"))?;
    }
    for (((name, _), m), v) in opt.params.iter().zip(&opt.m).zip(&opt.v) {
        copy(m, &format!("adam_m/{name}"))?;
        copy(v, &format!("adam_v/{name}"))?;
    }
    let steps: Vec<i64> = named
        .get("steps")
        .ok_or_else(|| missing("steps"))
        .and_then(|t| Vec::<i64>::try_from(t).map_err(Error::torch("reading steps")))?;
    opt.steps = steps.first().copied().unwrap_or(0) as u64;
    ema.set_steps(steps.get(1).copied().unwrap_or(0) as u64);
    Ok(())
}

/// The validation rows used for losses and evaluation: at most `max`, evenly spaced.
pub(crate) fn eval_rows(data: &Dataset, split: &Split, max: usize) -> Vec<usize> {
    let all = data.samples_of(&split.val);
    if all.len() <= max {
        return all;
    }
    (0..max).map(|i| all[i * all.len() / max]).collect()
}

/// The EMA's ε-loss on `rows` with noise fixed by the seed.
fn val_loss(
    policy: &Net,
    data: &Dataset,
    rows: &[usize],
    cfg: &TrainConfig,
    device: Device,
) -> Option<f64> {
    if rows.is_empty() {
        return None;
    }
    tch::manual_seed(seed_of(cfg.seed, EVAL, 0) as i64);
    let mut sum = 0.0;
    tch::no_grad(|| {
        for part in rows.chunks(cfg.batch_size) {
            let b = BatchTensors::gather(data, part, cfg.image_crop, None, device);
            let l = policy.loss(&b.obs(), &b.chunks, &b.mask).double_value(&[]);
            sum += l * part.len() as f64;
        }
    });
    Some(sum / rows.len() as f64)
}

/// Hand positions along a chunk decoded from row `row`'s state (the state itself first).
fn decode_hand(data: &Dataset, row: usize, chunk: &[[f64; 11]]) -> Vec<[f64; 3]> {
    let from = data.raw_states[row];
    std::iter::once(from)
        .chain(crate::eval::states(data, &from, chunk))
        .map(|s| [s.hand_p_m.x, s.hand_p_m.y, s.hand_p_m.z])
        .collect()
}

fn chunk_event(
    policy: &Net,
    data: &Dataset,
    rows: &[usize],
    cfg: &TrainConfig,
    epoch: usize,
    device: Device,
) -> Event {
    tch::manual_seed(seed_of(cfg.seed, EVAL, 1) as i64);
    let b = BatchTensors::gather(data, rows, cfg.image_crop, None, device);
    let sampled =
        tch::no_grad(|| policy.sample(&b.obs(), &policy.noise(b.state.size()[0], device)))
            .to_device(Device::Cpu);
    let mut out_s = Vec::new();
    let mut out_l = Vec::new();
    for (i, &row) in rows.iter().enumerate() {
        let s = crate::eval::rows(&sampled.get(i as i64));
        let l = crate::eval::rows(&data.chunks.get(row as i64));
        let mask: Vec<f32> = Vec::try_from(data.mask.get(row as i64)).unwrap_or_default();
        let valid: Vec<[f64; 11]> = l
            .into_iter()
            .zip(mask)
            .filter(|(_, m)| *m > 0.5)
            .map(|(a, _)| a)
            .collect();
        out_s.push(decode_hand(data, row, &s));
        out_l.push(decode_hand(data, row, &valid));
    }
    Event::Chunks {
        epoch,
        sampled: out_s,
        label: out_l,
    }
}

/// Trains `cfg` on `data` into the run folder `run`, reporting through `observe`, and returns
/// the run's `run.json`. Refuses a folder that holds a run unless resuming it, and a resume
/// whose data or settings differ from the checkpoint's; resuming a folder with no committed
/// epoch (a run killed in its first) starts it. Temporary files of killed writers are
/// removed first.
pub fn train(
    data: &Dataset,
    cfg: &TrainConfig,
    run: &Path,
    opts: &TrainOptions,
    observe: &mut dyn FnMut(&Event),
) -> Result<RunInfo, Error> {
    let device = opts.device;
    let ids = data.session_ids();
    let split = Split::by_session(&ids, cfg.val_fraction, cfg.seed);
    let train_rows = data.samples_of(&split.train);
    if train_rows.is_empty() {
        return Err(Error::NoSamples {
            label_set: data.source.label_set.clone(),
            sessions: split.train,
        });
    }
    let val_rows = eval_rows(data, &split, opts.eval_samples);
    let steps_per_epoch = train_rows.len().div_ceil(cfg.batch_size) as u64;
    let epochs = cfg.epochs_for(steps_per_epoch);
    let total = steps_per_epoch * epochs as u64;

    std::fs::create_dir_all(run).map_err(|source| Error::Io {
        source,
        path: run.to_path_buf(),
    })?;
    // What a killed writer left half-written: never committed, never read.
    for stale in stale_temporaries(run) {
        if let Err(e) = std::fs::remove_file(&stale) {
            tracing::warn!("could not remove the temporary file {stale:?}: {e}");
        }
    }
    let mut learner = Learner::new(cfg, device)?;
    // A run killed before its first epoch committed has nothing to resume: it starts.
    let committed = run.join(crate::run::RUN_JSON).exists();
    let mut info = if opts.resume && committed {
        learner.resume(run, data, cfg, &split)?
    } else {
        let progress = Progress {
            epochs_done: 0,
            steps_done: 0,
            total_steps: total,
            steps_per_epoch,
        };
        learner.fresh_run(run, data, cfg, split, train_rows.len(), progress)?
    };

    let first = info.progress.epochs_done;
    let last = opts
        .stop_after_epochs
        .map_or(epochs, |n| (first + n).min(epochs));
    for epoch in first..last {
        let started = Instant::now();
        let mut order = train_rows.clone();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed_of(
            cfg.seed,
            ORDER,
            epoch as u64,
        )));
        let (loss_sum, lr, seen) = learner.epoch(data, &order, cfg, total, epoch, observe);
        let seconds = started.elapsed().as_secs_f64();
        let metrics = EpochMetrics {
            epoch,
            train_loss: loss_sum / steps_per_epoch as f64,
            val_loss: val_loss(&learner.ema_policy, data, &val_rows, cfg, device),
            lr,
            samples_per_s: seen as f64 / seconds.max(1e-9),
            seconds,
        };
        tracing::info!(
            epoch,
            train_loss = metrics.train_loss,
            val_loss = metrics.val_loss,
            seconds = metrics.seconds,
            "epoch"
        );
        observe(&Event::Epoch(metrics.clone()));
        let shown = every_quarter(if val_rows.is_empty() {
            &train_rows
        } else {
            &val_rows
        });
        observe(&chunk_event(
            &learner.ema_policy,
            data,
            &shown,
            cfg,
            epoch,
            device,
        ));
        info.epochs.push(metrics);
        info.progress.epochs_done = epoch + 1;
        info.progress.steps_done = learner.opt.steps;
        // The checkpoint under its own name, then run.json naming its step (the commit),
        // then the checkpoints no run.json names any more.
        save_state(run, &learner.vs, &learner.ema, &learner.opt)?;
        info.write(run)?;
        for stale in stale_states(run, info.progress.steps_done) {
            if let Err(e) = std::fs::remove_file(&stale) {
                tracing::warn!("could not remove the old checkpoint {stale:?}: {e}");
            }
        }
    }
    if info.progress.epochs_done == epochs && info.offline.is_none() {
        let rows = if val_rows.is_empty() {
            &train_rows[..train_rows.len().min(opts.eval_samples)]
        } else {
            &val_rows[..]
        };
        let metrics = evaluate(&learner.ema_policy, data, rows, cfg, device);
        observe(&Event::Offline(metrics.clone()));
        info.offline = Some(metrics);
        info.write(run)?;
    }
    Ok(info)
}

/// Four rows spread over `rows`: the chunks a training recording shows each epoch.
fn every_quarter(rows: &[usize]) -> Vec<usize> {
    rows.iter()
        .step_by(rows.len().div_ceil(4).max(1))
        .copied()
        .collect()
}

/// The network being trained, its EMA shadow, and the optimiser.
struct Learner {
    vs: nn::VarStore,
    policy: Net,
    ema: Ema,
    ema_policy: Net,
    opt: AdamW,
}

impl Learner {
    /// A fresh network from `cfg.seed` (libtorch's generator seeded first, so the initial
    /// weights are the seed's), its EMA copy and a new optimiser.
    fn new(cfg: &TrainConfig, device: Device) -> Result<Self, Error> {
        tch::manual_seed(cfg.seed as i64);
        let vs = nn::VarStore::new(device);
        let policy = network(&vs, cfg);
        let shadow = nn::VarStore::new(device);
        let ema_policy = network(&shadow, cfg);
        let ema =
            Ema::new(shadow, &vs, &cfg.ema).map_err(Error::torch("copying weights to the EMA"))?;
        let opt = AdamW::new(&vs, cfg);
        Ok(Self {
            vs,
            policy,
            ema,
            ema_policy,
            opt,
        })
    }

    /// Trainable parameters.
    fn parameters(&self) -> i64 {
        self.vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum()
    }

    /// The run at `run` reloaded from its checkpoint: an error unless it was trained on the
    /// same data, settings and split, and its checkpoint is at the step `run.json` says.
    fn resume(
        &mut self,
        run: &Path,
        data: &Dataset,
        cfg: &TrainConfig,
        split: &Split,
    ) -> Result<RunInfo, Error> {
        let old = RunInfo::read(run)?;
        if old.data != data.source || old.config != *cfg || old.split != *split {
            return Err(Error::Run {
                path: run.to_path_buf(),
                reason: "--resume with other data or settings than the checkpoint's".into(),
            });
        }
        let state = state_path(run, old.progress.steps_done);
        load_state(&state, &self.vs, &mut self.ema, &mut self.opt)?;
        if self.opt.steps != old.progress.steps_done {
            return Err(Error::Run {
                path: state,
                reason: format!(
                    "checkpoint at step {}, run.json at {}",
                    self.opt.steps, old.progress.steps_done
                ),
            });
        }
        Ok(old)
    }

    /// A new run's record: an error if `run` holds one already.
    fn fresh_run(
        &self,
        run: &Path,
        data: &Dataset,
        cfg: &TrainConfig,
        split: Split,
        train_samples: usize,
        progress: Progress,
    ) -> Result<RunInfo, Error> {
        if run.join(crate::run::RUN_JSON).exists() {
            return Err(Error::Run {
                path: run.to_path_buf(),
                reason: "holds a run already: --resume it or choose another --out".into(),
            });
        }
        Ok(RunInfo {
            code_version: TRAINING_VERSION.into(),
            data: data.source.clone(),
            split,
            config: cfg.clone(),
            stats: data.stats.clone(),
            device: format!("{:?}", self.vs.device()).to_lowercase(),
            parameters: self.parameters(),
            train_samples,
            progress,
            epochs: Vec::new(),
            offline: None,
        })
    }

    /// One epoch of optimiser steps over the rows in `order`, batch by batch, each batch's
    /// crops and noise from the seed streams of its step: the summed batch losses, the last
    /// learning rate, and the samples seen.
    fn epoch(
        &mut self,
        data: &Dataset,
        order: &[usize],
        cfg: &TrainConfig,
        total: u64,
        epoch: usize,
        observe: &mut dyn FnMut(&Event),
    ) -> (f64, f64, usize) {
        let started = Instant::now();
        let device = self.vs.device();
        let max_crop = (cfg.image_resize - cfg.image_crop).max(0);
        let (mut loss_sum, mut lr, mut seen) = (0.0, 0.0, 0usize);
        for part in order.chunks(cfg.batch_size) {
            let step = self.opt.steps;
            let mut rng = ChaCha8Rng::seed_from_u64(seed_of(cfg.seed, CROPS, step));
            let offsets: Vec<(i64, i64)> = part
                .iter()
                .map(|_| {
                    (
                        rng.random_range(0..=max_crop),
                        rng.random_range(0..=max_crop),
                    )
                })
                .collect();
            let mut b = BatchTensors::gather(data, part, cfg.image_crop, Some(&offsets), device);
            apply_dropouts(&mut b, cfg, step);
            tch::manual_seed(seed_of(cfg.seed, TORCH, step) as i64);
            self.opt.zero_grad();
            let loss = self.policy.loss(&b.obs(), &b.chunks, &b.mask);
            loss.backward();
            lr = cfg.lr_at(step, total);
            self.opt.step(lr);
            self.ema.update(&self.vs);
            let l = loss.double_value(&[]);
            loss_sum += l;
            seen += part.len();
            observe(&Event::Step {
                epoch,
                step: self.opt.steps,
                total,
                loss: l,
                lr,
                samples_per_s: seen as f64 / started.elapsed().as_secs_f64().max(1e-9),
            });
        }
        (loss_sum, lr, seen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    fn rows_kept(t: &Tensor) -> Vec<bool> {
        let n = t.size()[0];
        (0..n)
            .map(|i| t.get(i).abs().sum(Kind::Float).double_value(&[]) > 0.0)
            .collect()
    }

    #[test]
    fn delta_state_dropout_zeroes_whole_rows_reproducibly() {
        let d = Tensor::ones([400, 11], (Kind::Float, Device::Cpu));
        let rng = |s| ChaCha8Rng::seed_from_u64(seed_of(0, DROPOUT, s));
        assert!(
            rows_kept(&drop_rows(&d, 0.0, &mut rng(0)))
                .iter()
                .all(|&k| k)
        );
        assert!(
            rows_kept(&drop_rows(&d, 1.0, &mut rng(0)))
                .iter()
                .all(|&k| !k)
        );
        let half = drop_rows(&d, 0.5, &mut rng(7));
        // Each row is kept whole or dropped whole.
        let sums = half.sum_dim_intlist([1i64].as_slice(), false, Kind::Float);
        let sums: Vec<f32> = sums.try_into().unwrap();
        assert!(sums.iter().all(|&s| s == 0.0 || s == 11.0), "{sums:?}");
        let kept = sums.iter().filter(|&&s| s > 0.0).count();
        assert!((160..=240).contains(&kept), "{kept} of 400 kept at 0.5");
        // The same step's stream drops the same rows; another step's drops others.
        assert_eq!(
            rows_kept(&half),
            rows_kept(&drop_rows(&d, 0.5, &mut rng(7)))
        );
        assert_ne!(
            rows_kept(&half),
            rows_kept(&drop_rows(&d, 0.5, &mut rng(8)))
        );
    }

    #[test]
    fn state_dropout_zeroes_s_t_and_delta_together_and_leaves_past_motion_dropout_as_it_was() {
        let (n, dims) = (400, 11);
        let batch = || BatchTensors {
            chest: Tensor::zeros([n, 3, 2, 2], (Kind::Float, Device::Cpu)),
            hand: Tensor::zeros([n, 3, 2, 2], (Kind::Float, Device::Cpu)),
            state: Tensor::ones([n, dims], (Kind::Float, Device::Cpu)),
            delta_state: Tensor::ones([n, dims], (Kind::Float, Device::Cpu)),
            chunks: Tensor::zeros([n, 16, dims], (Kind::Float, Device::Cpu)),
            mask: Tensor::ones([n, 16], (Kind::Float, Device::Cpu)),
        };
        let cfg = |delta: f64, state: f64| TrainConfig {
            delta_state_dropout: delta,
            state_dropout: state,
            ..TrainConfig::default()
        };
        // Off: nothing changes.
        let mut b = batch();
        apply_dropouts(&mut b, &cfg(0.0, 0.0), 3);
        assert!(
            rows_kept(&b.state)
                .iter()
                .chain(&rows_kept(&b.delta_state))
                .all(|&k| k)
        );
        // Past-motion dropout alone draws the rows it drew before state dropout existed.
        let mut b = batch();
        apply_dropouts(&mut b, &cfg(0.5, 0.0), 3);
        let mut rng = ChaCha8Rng::seed_from_u64(seed_of(0, DROPOUT, 3));
        let before = drop_rows(
            &Tensor::ones([n, dims], (Kind::Float, Device::Cpu)),
            0.5,
            &mut rng,
        );
        assert_eq!(rows_kept(&b.delta_state), rows_kept(&before));
        assert!(rows_kept(&b.state).iter().all(|&k| k));
        // State dropout takes s_t and Δs_{t-1} of the same samples, whole rows.
        let mut b = batch();
        apply_dropouts(&mut b, &cfg(0.0, 0.5), 3);
        let (state, delta) = (rows_kept(&b.state), rows_kept(&b.delta_state));
        assert_eq!(state, delta);
        let kept = state.iter().filter(|&&k| k).count();
        assert!((160..=240).contains(&kept), "{kept} of {n} kept at 0.5");
        let sums: Vec<f32> = b
            .state
            .sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
            .try_into()
            .unwrap();
        assert!(
            sums.iter().all(|&s| s == 0.0 || s == dims as f32),
            "{sums:?}"
        );
        // Both: Δs_{t-1} is dropped wherever either drew, s_t only where state dropout did.
        let mut both = batch();
        apply_dropouts(&mut both, &cfg(0.5, 0.5), 3);
        assert_eq!(rows_kept(&both.state), state);
        let expected: Vec<bool> = state
            .iter()
            .zip(rows_kept(&before))
            .map(|(&s, d)| s && d)
            .collect();
        assert_eq!(rows_kept(&both.delta_state), expected);
    }
}
