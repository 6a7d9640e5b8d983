//! Where chunks come from: a trained policy, or the replay of a catalog session's own labels
//! (to test the executor apart from learning, and the paper's open-loop replay check).

use std::path::Path;
use std::time::Instant;

use mumi_catalog::{At, Catalog};
use mumi_labeling::{Action, DIM, HORIZON, State, Variant, encode};
use mumi_training::{Observation, Policy, PoseErrors, RunInfo};

use crate::coherence::mean_chunk;
use crate::config::RobotConfig;
use crate::error::Error;

/// What a chunk source sees.
#[derive(Debug, Clone)]
pub struct Obs {
    /// Episode time of the observation, s.
    pub t_s: f64,
    /// `s_t`.
    pub state: State,
    /// `Δs_{t-1}`.
    pub delta_state: Action,
    /// Chest and hand JPEGs (when the source needs them).
    pub images: Option<[Vec<u8>; 2]>,
}

/// A chunk source.
pub trait ChunkSource: Send {
    /// Whether observations must carry images.
    fn needs_images(&self) -> bool;
    /// The frame of the hand in its states and actions (its label set's variant).
    fn variant(&self) -> Variant;
    /// A new episode starts: a stochastic source reseeds from `seed`, so an episode is
    /// reproducible from its seed.
    fn reset(&mut self, _seed: u64) {}
    /// `T_p` actions for an observation, and the network time it took (or is set to
    /// take), s.
    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error>;
    /// As [`infer`](Self::infer), with the draws the chunk is the mean of when the source
    /// leaves their reduction to the executor (a policy drawing with
    /// [`Consensus::Coherent`](mumi_training::Consensus::Coherent)); none by default.
    fn infer_with_draws(&mut self, obs: &Obs) -> Result<Inferred, Error> {
        let (actions, network_s) = self.infer(obs)?;
        Ok(Inferred {
            actions,
            draws: Vec::new(),
            network_s,
        })
    }
}

/// A chunk source's answer to one observation.
#[derive(Debug, Clone, Default)]
pub struct Inferred {
    /// `T_p` actions (none: no chunk).
    pub actions: Vec<Action>,
    /// The draws `actions` is the mean of, for the executor to reduce against its plan
    /// (see [`coherent_chunk`](crate::coherence::coherent_chunk)); empty when the source
    /// reduced them itself.
    pub draws: Vec<Vec<Action>>,
    /// Network time it took (or is set to take), s.
    pub network_s: f64,
}

/// A trained run, or an ensemble of runs trained on the same labels (another seed, say).
pub struct LearnedPolicy {
    policy: Policy,
    /// Further runs' policies: each samples its own chunk, and the chunk executed is the mean.
    members: Vec<Policy>,
    latency_s: Option<f64>,
    variant: Variant,
}

impl LearnedPolicy {
    /// Wraps a loaded policy trained on `variant` labels; `latency_s` replaces the measured
    /// network time when set (to study latency on a fast machine).
    pub fn new(policy: Policy, latency_s: Option<f64>, variant: Variant) -> Self {
        Self {
            policy,
            members: Vec::new(),
            latency_s,
            variant,
        }
    }

    /// Adds the policy of another run (from run folder `run`, loaded as `cfg` deploys it) to
    /// an ensemble: every observation, each member samples its chunk (its draws reduced by
    /// its consensus) and the chunk executed is their mean, action by action in the codec's
    /// 11 numbers (the quaternion renormalised). Trainings of one recipe differ from seed to
    /// seed; their mean keeps what they agree on. The members run one after another, so the
    /// measured network time is their sum. Refused when the run's labels are of another
    /// variant or its chunks of another length.
    pub fn with_member(
        mut self,
        run: &Path,
        policy: Policy,
        cfg: &RobotConfig,
    ) -> Result<Self, Error> {
        let other = Self::of_run(run, policy, self.latency_s, cfg)?;
        let horizon = |p: &Policy| p.config().policy.horizon;
        let reason = if other.variant != self.variant {
            Some(format!(
                "trained on {:?} labels, the ensemble's first run on {:?}",
                other.variant, self.variant
            ))
        } else if horizon(&other.policy) != horizon(&self.policy) {
            Some(format!(
                "its chunks are {} actions long, the ensemble's first run's {}",
                horizon(&other.policy),
                horizon(&self.policy)
            ))
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(Error::Run {
                run: run.to_path_buf(),
                reason,
            });
        }
        self.members.push(other.policy);
        Ok(self)
    }

    /// Runs in the ensemble (1: a single run).
    pub fn ensemble_size(&self) -> usize {
        1 + self.members.len()
    }

    /// `policy`, loaded from run folder `run`, as `cfg` deploys it: with the variant of the
    /// labels it was trained on (its states and actions in their frame), and `latency_s` as
    /// in [`new`](Self::new). Refused when the labels' frame grid is not the control period,
    /// or the run names a variant this build does not know.
    pub fn of_run(
        run: &Path,
        policy: Policy,
        latency_s: Option<f64>,
        cfg: &RobotConfig,
    ) -> Result<Self, Error> {
        let info = RunInfo::read(run)?;
        if let Some(period_s) = info.data.grid_period_s {
            cfg.check_grid_period(period_s)?;
        }
        let Some(variant) = Variant::from_name(&info.data.variant) else {
            return Err(Error::Run {
                run: run.to_path_buf(),
                reason: format!(
                    "trained on labels of variant {:?} (expected chest or global)",
                    info.data.variant
                ),
            });
        };
        Ok(Self::new(policy, latency_s, variant))
    }

    /// The network time its chunks are set to take, s (`None`: their measured time).
    pub fn network_s(&self) -> Option<f64> {
        self.latency_s
    }
}

impl ChunkSource for LearnedPolicy {
    fn needs_images(&self) -> bool {
        true
    }

    fn variant(&self) -> Variant {
        self.variant
    }

    fn reset(&mut self, seed: u64) {
        self.policy.seed(seed);
        // Each member its own noise: the same seed would draw the same noise in every one.
        for (k, m) in self.members.iter().enumerate() {
            m.seed(seed ^ (ENSEMBLE_SEED_SALT.wrapping_mul(k as u64 + 1)));
        }
    }

    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        let inferred = self.infer_with_draws(obs)?;
        Ok((inferred.actions, inferred.network_s))
    }

    fn infer_with_draws(&mut self, obs: &Obs) -> Result<Inferred, Error> {
        let Some([chest, hand]) = &obs.images else {
            return Err(Error::Robot {
                reason: "the learned policy needs images; the robot gave none".into(),
            });
        };
        let observation = Observation {
            chest_jpeg: chest,
            hand_jpeg: hand,
            state: obs.state,
            delta_state: obs.delta_state,
        };
        let t = Instant::now();
        let first = self.policy.predict(&observation)?;
        let (actions, draws) = if self.members.is_empty() {
            (first.actions, first.draws)
        } else {
            // Every member's draws pooled, for a coherent consensus over the ensemble.
            let mut chunks = vec![first.actions];
            let mut draws = first.draws;
            for m in &self.members {
                let p = m.predict(&observation)?;
                chunks.push(p.actions);
                draws.extend(p.draws);
            }
            (mean_chunk(&chunks), draws)
        };
        let measured = t.elapsed().as_secs_f64();
        Ok(Inferred {
            actions,
            draws,
            network_s: self.latency_s.unwrap_or(measured),
        })
    }
}

/// Mixed into an ensemble member's episode seed (times its index), so members draw apart.
const ENSEMBLE_SEED_SALT: u64 = 0x9E37_79B9_7F4A_7C15;

/// A session's own labels served as chunks by time. With the session's states, the chunk
/// for an observation at `t` (frame `k = round(t / dt)`) leads the robot from where it is to
/// the demonstration's state `k + 1`, then takes the demonstration's actions `k + 1 …`: its
/// waypoints are the demonstration's states, so tracking error does not accumulate. Without
/// states (a synthetic action list) the chunk is actions `k …`. Served after a set delay;
/// stalls (never answers) when asked to, for watchdog tests.
pub struct ReplayPolicy {
    actions: Vec<Action>,
    states: Option<Vec<State>>,
    variant: Variant,
    dt_s: f64,
    delay_s: f64,
    stall_after_s: Option<f64>,
    name: String,
    /// Whether requests carry the cameras (for a recording; the replay does not use them).
    images: bool,
}

/// One session of a label set, as a replay reads it.
#[derive(Debug, Clone)]
pub struct ReplayLabels {
    /// Its states.
    pub states: Vec<State>,
    /// Its valid actions (one fewer than the states).
    pub actions: Vec<Action>,
    /// The label set's variant.
    pub variant: Variant,
    /// The period of the session's frame grid, s: the step of each action.
    pub grid_period_s: f64,
}

impl ReplayLabels {
    /// Session `session`'s labels in label set `label_set`, as `snapshot` (or the newest
    /// version) pins them.
    pub fn from_catalog(
        catalog: &Path,
        label_set: &str,
        snapshot: Option<&str>,
        session: &str,
    ) -> Result<Self, Error> {
        let cat = Catalog::open_existing(catalog)?;
        let at = snapshot.map_or(At::Latest, |s| At::Snapshot(s.to_owned()));
        let set = cat.label_set(&at, label_set)?;
        let bad = |reason: String| Error::Replay {
            session: session.into(),
            reason,
        };
        let variant = Variant::from_name(&set.header.variant).ok_or_else(|| {
            bad(format!(
                "label set {label_set:?} names variant {:?}, not chest or global",
                set.header.variant
            ))
        })?;
        let (mut states, mut actions, mut stamps) = (Vec::new(), Vec::new(), Vec::new());
        for (i, row) in set.rows.iter().enumerate() {
            if row.session_id != session {
                continue;
            }
            stamps.push(row.t_ns);
            let s = State::from_slice(&row.state)
                .ok_or_else(|| bad(format!("label row {i}: a state of {DIM} numbers")))?;
            states.push(s);
            if row.valid {
                let a = Action::from_slice(&row.action)
                    .ok_or_else(|| bad(format!("label row {i}: an action of {DIM} numbers")))?;
                actions.push(a);
            }
        }
        if actions.is_empty() {
            return Err(bad(format!(
                "no valid labels in label set {label_set:?} (sessions are named by id: `mumi catalog ls`)"
            )));
        }
        let grid_period_s = mumi_labeling::grid_period_s(&stamps)
            .ok_or_else(|| bad("fewer than two labelled frames: no grid period".into()))?;
        Ok(Self {
            states,
            actions,
            variant,
            grid_period_s,
        })
    }
}

/// A catalog session as a replay needs it: id, task, the scene it was recorded in.
#[derive(Debug, Clone)]
pub struct ReplaySession {
    /// Session id.
    pub id: String,
    /// Its task.
    pub task: mumi_sim::Task,
    /// Its scene, when its record holds one (sessions of the synthetic rig).
    pub scene: Option<mumi_sim::SceneSpec>,
}

/// The accepted sessions of `catalog` whose id starts with `prefix` (every one for `None`),
/// in id order.
pub fn replay_sessions(catalog: &Path, prefix: Option<&str>) -> Result<Vec<ReplaySession>, Error> {
    let cat = Catalog::open_existing(catalog)?;
    let bad = |reason: String| Error::Replay {
        session: prefix.unwrap_or("*").into(),
        reason,
    };
    let mut out = Vec::new();
    for record in cat.session_records(&At::Latest)? {
        let id = &record.session_id;
        if !record.accepted || prefix.is_some_and(|p| !id.starts_with(p)) {
            continue;
        }
        let task = mumi_sim::Task::from_name(&record.task)
            .map_err(|e| bad(format!("session {id}: task {:?}: {e}", record.task)))?;
        let scene = match &record.scene {
            Some(json) => Some(
                mumi_sim::SceneSpec::from_json(json)
                    .map_err(|e| bad(format!("session {id}: {e}")))?,
            ),
            None => None,
        };
        out.push(ReplaySession {
            id: id.clone(),
            task,
            scene,
        });
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(out)
}

impl ReplayPolicy {
    /// Replays `actions` (one per `dt_s`, the hand in the chest frame) with network delay
    /// `delay_s`.
    pub fn new(name: &str, actions: Vec<Action>, dt_s: f64, delay_s: f64) -> Self {
        Self {
            actions,
            states: None,
            variant: Variant::Chest,
            dt_s,
            delay_s,
            stall_after_s: None,
            name: name.into(),
            images: false,
        }
    }

    /// Replays a session's labels through its states, one action per period of its grid.
    pub fn of_labels(name: &str, labels: ReplayLabels, delay_s: f64) -> Self {
        Self {
            actions: labels.actions,
            states: Some(labels.states),
            variant: labels.variant,
            dt_s: labels.grid_period_s,
            delay_s,
            stall_after_s: None,
            name: name.into(),
            images: false,
        }
    }

    /// Asks for the cameras at every request, which it does not use, so that a recording of
    /// the replay shows what the robot saw.
    pub fn observing_images(mut self, on: bool) -> Self {
        self.images = on;
        self
    }

    /// Never answers after `t_s` (a stalled policy).
    pub fn stall_after(mut self, t_s: f64) -> Self {
        self.stall_after_s = Some(t_s);
        self
    }

    /// When a request at `t_s` is answered: `None` for a stall.
    pub fn answers(&self, t_s: f64) -> bool {
        self.stall_after_s.is_none_or(|s| t_s < s)
    }

    /// The session replayed.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The replayed session's length, s.
    pub fn duration_s(&self) -> f64 {
        self.actions.len() as f64 * self.dt_s
    }
}

impl ChunkSource for ReplayPolicy {
    fn needs_images(&self) -> bool {
        self.images
    }

    fn variant(&self) -> Variant {
        self.variant
    }

    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        if !self.answers(obs.t_s) {
            return Ok((Vec::new(), f64::INFINITY));
        }
        let k = (obs.t_s / self.dt_s).round().max(0.0) as usize;
        let hold = Action::hold(obs.state.gripper);
        let mut chunk: Vec<Action> = (0..HORIZON)
            .map(|i| self.actions.get(k + i).copied().unwrap_or(hold))
            .collect();
        if let Some(states) = &self.states {
            // From where the robot is to the demonstration's next state.
            let next = states.get(k + 1).or(states.last());
            if let Some(next) = next {
                chunk[0] = encode(&obs.state, next);
            }
            let last_gripper = states.last().map_or(obs.state.gripper, |s| s.gripper);
            for (i, a) in chunk.iter_mut().enumerate().skip(1) {
                *a = self
                    .actions
                    .get(k + i)
                    .copied()
                    .unwrap_or(Action::hold(last_gripper));
            }
        }
        Ok((chunk, self.delay_s))
    }
}

/// A source whose chunks are executed, with a second one asked the same observations and
/// never executed: its chunks measured against the first's, both decoded to poses from the
/// observation's state. Beside a replay, whose chunk leads from where the robot is along the
/// demonstration, it is the offline evaluation on the robot's own cameras and state — the
/// gap between it and `mumi eval offline` is the gap between the demonstrations' observations
/// and the robot's.
pub struct Shadowed<'a> {
    primary: &'a mut dyn ChunkSource,
    shadow: &'a mut dyn ChunkSource,
    errors: &'a mut PoseErrors,
}

impl<'a> Shadowed<'a> {
    /// Executes `primary`'s chunks; `shadow`'s (of the same hand frame) go into `errors`.
    pub fn new(
        primary: &'a mut dyn ChunkSource,
        shadow: &'a mut dyn ChunkSource,
        errors: &'a mut PoseErrors,
    ) -> Result<Self, Error> {
        if primary.variant() != shadow.variant() {
            return Err(Error::Robot {
                reason: format!(
                    "the shadow policy's states are {}-relative, the executed source's {}: they cannot be compared",
                    shadow.variant().name(),
                    primary.variant().name()
                ),
            });
        }
        Ok(Self {
            primary,
            shadow,
            errors,
        })
    }
}

impl ChunkSource for Shadowed<'_> {
    fn needs_images(&self) -> bool {
        self.primary.needs_images() || self.shadow.needs_images()
    }

    fn variant(&self) -> Variant {
        self.primary.variant()
    }

    fn reset(&mut self, seed: u64) {
        self.primary.reset(seed);
        self.shadow.reset(seed);
    }

    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        let inferred = self.infer_with_draws(obs)?;
        Ok((inferred.actions, inferred.network_s))
    }

    fn infer_with_draws(&mut self, obs: &Obs) -> Result<Inferred, Error> {
        let executed = self.primary.infer_with_draws(obs)?;
        if !executed.actions.is_empty() {
            let (shadowed, _) = self.shadow.infer(obs)?;
            let decode = |a: &[Action]| mumi_labeling::decode(&obs.state, a);
            self.errors
                .add(&obs.state, &decode(&shadowed), &decode(&executed.actions));
        }
        Ok(executed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::Se2;
    use nalgebra::{UnitQuaternion, Vector3};

    /// An ensemble's chunk is its members' mean: base, hand, gripper, and the rotation halfway
    /// (a unit quaternion); as long as the shortest member's.
    #[test]
    fn an_ensembles_chunk_is_the_mean_of_its_members() {
        let turn = |deg: f64| UnitQuaternion::from_euler_angles(0.0, 0.0, deg.to_radians());
        let a = Action {
            base: Se2::new(0.02, 0.0, 0.10),
            dp_m: Vector3::new(0.01, 0.0, -0.02),
            dq: turn(10.0),
            gripper: 1.0,
        };
        let b = Action {
            base: Se2::new(0.00, 0.01, 0.00),
            dp_m: Vector3::new(0.03, 0.02, 0.0),
            dq: turn(0.0),
            gripper: 0.0,
        };
        let mean = mean_chunk(&[vec![a; 16], vec![b; 12]]);
        assert_eq!(mean.len(), 12);
        let m = mean[11];
        assert!((m.base.x_m - 0.01).abs() < 1e-12 && (m.base.y_m - 0.005).abs() < 1e-12);
        assert!((m.base.yaw_rad - 0.05).abs() < 1e-12);
        assert!((m.dp_m - Vector3::new(0.02, 0.01, -0.01)).norm() < 1e-12);
        assert!((m.gripper - 0.5).abs() < 1e-12);
        assert!(
            (m.dq.angle().to_degrees() - 5.0).abs() < 1e-6,
            "{}",
            m.dq.angle()
        );
    }

    #[test]
    fn replay_serves_chunks_by_time_and_pads_with_hold() {
        let acts: Vec<Action> = (0..20)
            .map(|i| Action {
                base: Se2::new(0.01 * i as f64, 0.0, 0.0),
                ..Action::hold(1.0)
            })
            .collect();
        let mut r = ReplayPolicy::new("s", acts, 0.1, 0.142);
        let obs = Obs {
            t_s: 0.5,
            state: State {
                base: Se2::identity(),
                hand_p_m: Vector3::zeros(),
                hand_q: UnitQuaternion::identity(),
                gripper: 0.3,
            },
            delta_state: Action::hold(0.3),
            images: None,
        };
        let (chunk, delay) = r.infer(&obs).unwrap();
        assert_eq!((chunk.len(), delay), (16, 0.142));
        assert!((chunk[0].base.x_m - 0.05).abs() < 1e-12);
        assert_eq!(chunk[15], Action::hold(0.3)); // index 20: past the end
        let mut r = r.stall_after(0.4);
        assert!(r.infer(&obs).unwrap().0.is_empty());
    }

    #[test]
    fn a_shadow_is_measured_against_the_executed_chunk_and_never_executed() {
        let walk: Vec<Action> = (0..20)
            .map(|_| Action {
                base: Se2::new(0.01, 0.0, 0.0),
                ..Action::hold(1.0)
            })
            .collect();
        let mut executed = ReplayPolicy::new("walk", walk, 0.1, 0.142);
        // The shadow stands still: at step i of the chunk it is 1 cm · (i + 1) behind.
        let mut shadow = ReplayPolicy::new("stand", vec![Action::hold(1.0); 20], 0.1, 0.0);
        let mut errors = PoseErrors::default();
        let mut s = Shadowed::new(&mut executed, &mut shadow, &mut errors).unwrap();
        let obs = Obs {
            t_s: 0.0,
            state: State {
                base: Se2::identity(),
                hand_p_m: Vector3::new(0.0, 0.2, 0.4),
                hand_q: UnitQuaternion::identity(),
                gripper: 1.0,
            },
            delta_state: Action::hold(1.0),
            images: None,
        };
        let (chunk, delay) = s.infer(&obs).unwrap();
        assert_eq!(delay, 0.142);
        assert!(chunk.iter().all(|a| (a.base.x_m - 0.01).abs() < 1e-12));
        assert!(!s.needs_images());
        let m = errors.metrics();
        assert_eq!(m.samples, 1);
        // Mean over 16 steps of 1 cm · (i + 1): 8.5 cm.
        assert!((m.base_mm - 85.0).abs() < 1e-6, "{m:?}");
        assert!(m.hand_mm.abs() < 1e-9 && m.normalised_l1.is_nan());
        assert!(m.gripper_events.is_none());
    }

    #[test]
    fn replay_through_states_leads_back_onto_the_demonstration() {
        let states: Vec<State> = (0..20)
            .map(|i| State {
                base: Se2::new(0.03 * i as f64, 0.0, 0.0),
                hand_p_m: Vector3::new(0.1, 0.2, 0.3 + 0.01 * i as f64),
                hand_q: UnitQuaternion::identity(),
                gripper: 1.0,
            })
            .collect();
        let actions: Vec<Action> = states.windows(2).map(|w| encode(&w[0], &w[1])).collect();
        let labels = ReplayLabels {
            states: states.clone(),
            actions,
            variant: Variant::Chest,
            grid_period_s: 0.1,
        };
        let mut r = ReplayPolicy::of_labels("s", labels, 0.0);
        // The robot is 2 cm behind and 1 cm low at t = 0.5 (frame 5).
        let mut here = states[5];
        here.base = Se2::new(0.13, 0.0, 0.0);
        here.hand_p_m.z -= 0.01;
        let obs = Obs {
            t_s: 0.5,
            state: here,
            delta_state: Action::hold(1.0),
            images: None,
        };
        let (chunk, _) = r.infer(&obs).unwrap();
        let rolled = mumi_labeling::decode(&here, &chunk);
        for (i, s) in rolled.iter().take(10).enumerate() {
            let want = &states[(6 + i).min(19)];
            assert!((s.base.x_m - want.base.x_m).abs() < 1e-9, "{i}");
            assert!((s.hand_p_m - want.hand_p_m).norm() < 1e-9, "{i}");
        }
    }
}
