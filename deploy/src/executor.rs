//! The receding-horizon executor (paper §IV-C, §IV-D), free of clocks and threads: the
//! runners call [`Executor::tick`] at the control rate and [`Executor::splice`] when a chunk
//! arrives; it decides when the next inference is due, turns waypoints into filtered
//! commands, and keeps the per-splice record every summary is built from.
//!
//! A chunk's actions are rolled forward from the observation-time state with the labeling
//! codec into waypoints (states); each tick commands the base towards the next waypoint over
//! one period and the arm to its hand pose. With no waypoint left, the base is stopped at once
//! and the arm held.

use std::collections::VecDeque;

use mumi_kinematics::{Isometry3, Translation3, wrap_angle};
use mumi_labeling::{Action, State, Variant, decode};
use serde::{Deserialize, Serialize};

use crate::coherence::{coherent_chunk, gripper_coherent_chunk};
use crate::config::{BaseAnchor, HandAnchor, RobotConfig};
use crate::frames::{chest_hand, policy_hand};
use crate::matching::match_index;
use crate::safety::{BaseCommand, SafetyFilter};

/// A chunk from the policy.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// When its observation was taken, s.
    pub obs_time_s: f64,
    /// The observation-time state.
    pub obs_state: State,
    /// The actions, `T_p` of them.
    pub actions: Vec<Action>,
    /// The draws `actions` is the mean of, when the executor is to reduce them against its
    /// plan ([`coherent_chunk`]); empty otherwise.
    pub draws: Vec<Vec<Action>>,
    /// Image acquisition time, s (Δ_in).
    pub input_s: f64,
    /// Network time, s (Δ_net).
    pub network_s: f64,
}

/// What one splice did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Splice {
    /// When the chunk took over, s.
    pub t_s: f64,
    /// The first executed action.
    pub i_star: usize,
    /// Waypoints dropped before it (= `i*`).
    pub dropped: usize,
    /// Waypoints of the previous chunk left unexecuted.
    pub replaced: usize,
    /// The first executed base waypoint lies behind the current pose along the heading.
    pub backward: bool,
    /// Δ_in, ms.
    pub input_ms: f64,
    /// Δ_net, ms.
    pub network_ms: f64,
    /// Δ_exe, ms (filled with the first command of the chunk).
    pub dispatch_ms: f64,
}

impl Splice {
    /// Δ_in + Δ_net + Δ_exe, ms.
    pub fn total_ms(&self) -> f64 {
        self.input_ms + self.network_ms + self.dispatch_ms
    }
}

/// One control tick's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Filtered base command.
    pub base: BaseCommand,
    /// Filtered chest-relative hand target.
    pub chest_from_hand: Isometry3<f64>,
    /// Gripper target in `[0, 1]`.
    pub gripper: f64,
    /// The waypoint commanded (`None`: stopped, no waypoint left).
    pub target: Option<State>,
}

impl Command {
    /// Whether the base is commanded to stand still.
    pub fn is_stop(&self) -> bool {
        self.target.is_none()
    }
}

/// The executor.
#[derive(Debug, Clone)]
pub struct Executor {
    cfg: RobotConfig,
    variant: Variant,
    filter: SafetyFilter,
    waypoints: VecDeque<State>,
    executed: usize,
    in_flight: bool,
    latency_estimate_s: f64,
    splices: Vec<Splice>,
    awaiting_dispatch: Option<usize>,
    last_target: Option<State>,
    reference: Option<State>,
    tracking_sq: Vec<f64>,
    commanded_v: Vec<f64>,
    stops: usize,
    /// The hand target last sent to the arm (`chest_from_hand`, after the safety filter).
    commanded_hand: Option<Isometry3<f64>>,
    /// [`commanded_hand`](Self::commanded_hand) when the chunk in flight was requested.
    request_anchor: Option<Isometry3<f64>>,
    /// The plan's base reference when the chunk in flight was requested (see
    /// [`BaseAnchor`]).
    request_base: Option<mumi_kinematics::Se2>,
    /// The waypoints left when the chunk in flight was requested: the plan its draws are
    /// held to ([`coherent_chunk`]).
    request_plan: Vec<State>,
    /// The last chunk spliced in, rolled out: its start and a state per action.
    last_rolled: Vec<State>,
}

/// `new` moved `w` of the way to `old`: base x, y and heading (on the shorter arc), hand
/// position and rotation (slerp), gripper. A waypoint of the temporal ensemble
/// ([`RobotConfig::plan_weight`]); both in the same frames (one executor's).
fn blend(new: &State, old: &State, w: f64) -> State {
    let base = mumi_kinematics::Se2::new(
        new.base.x_m + w * (old.base.x_m - new.base.x_m),
        new.base.y_m + w * (old.base.y_m - new.base.y_m),
        new.base.yaw_rad + w * wrap_angle(old.base.yaw_rad - new.base.yaw_rad),
    );
    let pose = |s: &State| Isometry3::from_parts(Translation3::from(s.hand_p_m), s.hand_q);
    let hand = mumi_kinematics::interpolate(&pose(new), &pose(old), w);
    State {
        base,
        hand_p_m: hand.translation.vector,
        hand_q: hand.rotation,
        gripper: new.gripper + w * (old.gripper - new.gripper),
    }
}

/// The temporal ensemble of a new chunk `fresh` (from the state of now on) with the `plan`
/// left (its reference, then its waypoints), each waypoint `w` the plan's: past the plan's
/// end, the plan is continued by the new chunk's own motion from its last waypoint, so the
/// blend has no step where the plan runs out.
fn blend_with_plan(fresh: &mut [State], plan: &[State], w: f64) {
    let Some(&old_last) = plan.last() else {
        return;
    };
    // The new chunk's waypoint beside the plan's last; none when the plan outlasts it.
    let new_last = fresh.get(plan.len() - 1).copied();
    for (k, new) in fresh.iter_mut().enumerate() {
        let old = match (plan.get(k), new_last) {
            (Some(old), _) => *old,
            (None, Some(new_last)) => State {
                base: old_last.base * new_last.base.between(&new.base),
                hand_p_m: old_last.hand_p_m + (new.hand_p_m - new_last.hand_p_m),
                hand_q: new.hand_q * new_last.hand_q.inverse() * old_last.hand_q,
                gripper: (old_last.gripper + new.gripper - new_last.gripper).clamp(0.0, 1.0),
            },
            (None, None) => break,
        };
        *new = blend(new, &old, w);
    }
}

impl Executor {
    /// An executor with nothing to execute yet, for states whose hand is in `variant`'s
    /// frame (the policy's label set's).
    pub fn new(cfg: &RobotConfig, variant: Variant) -> Self {
        Self {
            filter: SafetyFilter::new(&cfg.limits, cfg.dt_s()),
            cfg: cfg.clone(),
            variant,
            waypoints: VecDeque::new(),
            executed: 0,
            in_flight: false,
            latency_estimate_s: 0.15,
            splices: Vec::new(),
            awaiting_dispatch: None,
            last_target: None,
            reference: None,
            tracking_sq: Vec::new(),
            commanded_v: Vec::new(),
            stops: 0,
            commanded_hand: None,
            request_anchor: None,
            request_base: None,
            request_plan: Vec::new(),
            last_rolled: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &RobotConfig {
        &self.cfg
    }

    /// Whether an inference should be requested now: none is running, and the current chunk
    /// will have executed `T_a` waypoints by the time one requested now is expected back (or
    /// there is no chunk).
    pub fn wants_inference(&self) -> bool {
        if self.in_flight {
            return false;
        }
        if self.waypoints.is_empty() {
            return true;
        }
        let lead = (self.latency_estimate_s / self.cfg.dt_s()).ceil() as usize;
        self.executed + lead >= self.cfg.executed
    }

    /// Marks an inference as requested, for an observation taken now: its chunk's hand
    /// waypoints will start from the hand target of now (see [`HandAnchor`]), its base
    /// waypoints from the base reference of now (see [`BaseAnchor`]).
    pub fn requested(&mut self) {
        self.in_flight = true;
        self.request_anchor = self.commanded_hand;
        self.request_base = self.reference.map(|r| r.base);
        self.request_plan = self.waypoints.iter().copied().collect();
    }

    /// The hand target `want` led by the arm's lag (`tracking.arm_lag_s`): the plan's hand
    /// velocity — from `from`, the hand of the waypoint the robot should be at now, to
    /// `want`, the next, both of one chunk — times the lag, added in translation and
    /// rotation, so a first-order arm with that time constant tracks the waypoints. The
    /// velocity is the chunk's own, never a difference across a splice (a new chunk's jump
    /// is not a velocity to lead).
    fn lead(&self, from: Isometry3<f64>, want: Isometry3<f64>) -> Isometry3<f64> {
        let k = self.cfg.tracking.arm_lag_s / self.cfg.dt_s();
        if k <= 0.0 {
            return want;
        }
        let dp = want.translation.vector - from.translation.vector;
        let turn = (want.rotation * from.rotation.inverse()).powf(k);
        Isometry3::from_parts(
            Translation3::from(want.translation.vector + dp * k),
            turn * want.rotation,
        )
    }

    /// `state` with its hand replaced by `commanded` (a `chest_from_hand` target) in the
    /// policy's frame, when the config anchors chunks at the commanded hand.
    fn anchored(&self, state: &State, commanded: Option<Isometry3<f64>>) -> State {
        match (self.cfg.hand_anchor, commanded) {
            (HandAnchor::Commanded | HandAnchor::Target, Some(hand)) => {
                let p = policy_hand(self.variant, &state.base, &hand, &self.cfg.mount);
                State {
                    hand_p_m: p.translation.vector,
                    hand_q: p.rotation,
                    ..*state
                }
            }
            _ => *state,
        }
    }

    /// The hand target last sent to the arm (`chest_from_hand`, after the safety filter);
    /// `None` before the first tick.
    pub fn commanded_hand(&self) -> Option<Isometry3<f64>> {
        self.commanded_hand
    }

    /// The last chunk spliced in as it was executed: rolled out from its anchored start (a
    /// state per action after the start), its draws reduced; empty before the first.
    pub fn last_rolled(&self) -> &[State] {
        &self.last_rolled
    }

    /// Waypoints left.
    pub fn remaining(&self) -> usize {
        self.waypoints.len()
    }

    /// A chunk arrives at `now_s` with the robot at `current`: matched, spliced in.
    pub fn splice(&mut self, chunk: &Chunk, now_s: f64, current: &State) -> Splice {
        self.in_flight = false;
        let elapsed = (now_s - chunk.obs_time_s).max(0.0);
        self.latency_estimate_s = 0.7 * self.latency_estimate_s + 0.3 * elapsed;
        // Rolled out and matched where the arm was told to be, not where its lag left it.
        let anchor = self.request_anchor.take();
        let mut start = self.anchored(&chunk.obs_state, anchor);
        if let (BaseAnchor::Reference, Some(base)) =
            (self.cfg.base_anchor, self.request_base.take())
        {
            start.base = base;
        }
        let now = self.anchored(current, self.commanded_hand);
        let plan = std::mem::take(&mut self.request_plan);
        let actions = if chunk.draws.is_empty() {
            chunk.actions.clone()
        } else if let Some(band) = self.cfg.coherent_gripper_band {
            gripper_coherent_chunk(&chunk.draws, &plan, band)
        } else {
            coherent_chunk(
                &start,
                &chunk.draws,
                &plan,
                &self.cfg.weights,
                self.cfg.coherent_keep,
            )
        };
        let rolled: Vec<State> = std::iter::once(start)
            .chain(decode(&start, &actions))
            .collect();
        let i_star = match_index(
            self.cfg.matching,
            &rolled,
            &now,
            elapsed,
            self.cfg.dt_s(),
            &self.cfg.weights,
        );
        let replaced = self.waypoints.len();
        // From the state of now on, blended with the plan where the two overlap.
        let mut fresh: Vec<State> = rolled[i_star..].to_vec();
        if let Some(reference) = self.reference.filter(|_| self.cfg.plan_weight > 0.0) {
            let plan: Vec<State> = std::iter::once(reference)
                .chain(self.waypoints.iter().copied())
                .collect();
            blend_with_plan(&mut fresh, &plan, self.cfg.plan_weight);
        }
        self.reference = Some(fresh[0]);
        self.waypoints = fresh.into_iter().skip(1).collect();
        self.last_rolled = rolled;
        self.executed = 0;
        let backward = self.waypoints.front().is_some_and(|first| {
            current.base.between(&first.base).x_m < -self.cfg.backward_tolerance_m
        });
        let s = Splice {
            t_s: now_s,
            i_star,
            dropped: i_star,
            replaced,
            backward,
            input_ms: chunk.input_s * 1e3,
            network_ms: chunk.network_s * 1e3,
            dispatch_ms: 0.0,
        };
        self.splices.push(s);
        self.awaiting_dispatch = Some(self.splices.len() - 1);
        s
    }

    /// The command of this tick for the robot at `current` (its hand at `chest_from_hand`).
    pub fn tick(&mut self, current: &State, chest_from_hand: &Isometry3<f64>) -> Command {
        let dt = self.cfg.dt_s();
        if let Some(prev) = self.last_target {
            let d = prev.base.translation() - current.base.translation();
            self.tracking_sq.push(d.norm_squared());
        }
        let cmd = match self.waypoints.pop_front() {
            Some(target) => {
                self.executed += 1;
                // Feedforward from the waypoint the robot should be at now to the next, plus
                // feedback on the error to the former (a unicycle tracking law, Kanayama
                // et al. 1990).
                let reference = self.reference.unwrap_or(*current);
                let step = reference.base.between(&target.base);
                let (v_ff, w_ff) = (step.x_m / dt, wrap_angle(step.yaw_rad) / dt);
                let e = current.base.between(&reference.base);
                let e_yaw = wrap_angle(e.yaw_rad);
                let g = &self.cfg.tracking;
                let base = self.filter.base(BaseCommand {
                    v_mps: v_ff * e_yaw.cos() + g.k_x * e.x_m,
                    omega_radps: w_ff
                        + v_ff * (g.k_y * e.y_m + g.k_yaw * e_yaw.sin())
                        + g.k_turn * e_yaw,
                    lateral_mps: step.y_m / dt + g.k_x * e.y_m,
                });
                self.reference = Some(target);
                // A hand held in the start's frame (global labels) goes to the arm through
                // the base one planned step on, where it is when the command has taken
                // effect; through the base of now, the arm would trail the body's motion.
                let hand_of = |w: &State, base: &mumi_kinematics::Se2| {
                    let hand = Isometry3::from_parts(Translation3::from(w.hand_p_m), w.hand_q);
                    chest_hand(self.variant, base, &hand, &self.cfg.mount)
                };
                let want = hand_of(&target, &(current.base * step));
                let want = self.lead(hand_of(&reference, &current.base), want);
                let hand = self.filter.hand(&want, &self.cfg.mount);
                self.commanded_hand = Some(hand);
                self.last_target = Some(target);
                Command {
                    base,
                    chest_from_hand: hand,
                    gripper: target.gripper.clamp(0.0, 1.0),
                    target: Some(target),
                }
            }
            None => {
                self.stops += 1;
                self.last_target = None;
                self.reference = None;
                self.filter.hold_hand(chest_from_hand);
                self.commanded_hand = Some(*chest_from_hand);
                Command {
                    base: self.filter.stop(),
                    chest_from_hand: *chest_from_hand,
                    gripper: current.gripper,
                    target: None,
                }
            }
        };
        self.commanded_v.push(cmd.base.v_mps);
        cmd
    }

    /// Records the dispatch time of the first command after a splice, s.
    pub fn dispatched(&mut self, dispatch_s: f64) {
        if let Some(i) = self.awaiting_dispatch.take() {
            self.splices[i].dispatch_ms = dispatch_s * 1e3;
        }
    }

    /// Every splice so far.
    pub fn splices(&self) -> &[Splice] {
        &self.splices
    }

    /// Ticks with no waypoint to execute.
    pub fn stops(&self) -> usize {
        self.stops
    }

    /// RMS distance between the robot and the waypoint commanded one tick before, m.
    pub fn tracking_rmse_m(&self) -> f64 {
        if self.tracking_sq.is_empty() {
            return 0.0;
        }
        (self.tracking_sq.iter().sum::<f64>() / self.tracking_sq.len() as f64).sqrt()
    }

    /// Largest jerk of the commanded forward speed, m/s³.
    pub fn max_jerk(&self) -> f64 {
        let dt = self.cfg.dt_s();
        self.commanded_v
            .windows(3)
            .map(|w| ((w[2] - 2.0 * w[1] + w[0]) / (dt * dt)).abs())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::Matching;
    use mumi_kinematics::Se2;
    use nalgebra::{UnitQuaternion, Vector3};

    fn state(x: f64) -> State {
        State {
            base: Se2::new(x, 0.0, 0.0),
            hand_p_m: Vector3::new(0.0, 0.2, 0.4),
            hand_q: UnitQuaternion::identity(),
            gripper: 1.0,
        }
    }

    fn forward_chunk(obs_x: f64, t: f64) -> Chunk {
        Chunk {
            obs_time_s: t,
            obs_state: state(obs_x),
            actions: vec![
                Action {
                    base: Se2::new(0.03, 0.0, 0.0),
                    ..Action::hold(1.0)
                };
                16
            ],
            draws: Vec::new(),
            input_s: 0.033,
            network_s: 0.087,
        }
    }

    #[test]
    fn splices_match_and_count_backward_corrections() {
        for (mode, i_star, backward) in [
            (Matching::State, 1, false),
            (Matching::Time, 1, false),
            (Matching::None, 0, true),
        ] {
            let cfg = RobotConfig {
                matching: mode,
                ..RobotConfig::default()
            };
            let mut ex = Executor::new(&cfg, Variant::Chest);
            // Observed at x = 0, arriving 142 ms later with the robot at 4.26 cm.
            let s = ex.splice(&forward_chunk(0.0, 0.0), 0.142, &state(0.0426));
            assert_eq!((s.i_star, s.backward), (i_star, backward), "{mode:?}");
            assert_eq!(ex.remaining(), 16 - i_star);
        }
    }

    /// A chunk moving the hand 1 cm per step along x, from `state(0.0)`.
    fn reach_chunk(t: f64) -> Chunk {
        Chunk {
            actions: vec![
                Action {
                    dp_m: Vector3::new(0.01, 0.0, 0.0),
                    ..Action::hold(1.0)
                };
                16
            ],
            ..forward_chunk(0.0, t)
        }
    }

    /// The arm-lag feedforward leads the hand command by the lag times the chunk's own
    /// hand velocity, never by a splice's jump; the commanded anchor rolls a new chunk from
    /// where the arm was told to be, the measured one from where the (lagging) arm is.
    #[test]
    fn a_lagging_arm_is_led_and_chunks_can_start_from_its_target() {
        let x = |c: &Command| c.chest_from_hand.translation.vector.x;
        let arm = Isometry3::identity();
        let mut lag = RobotConfig::default();
        lag.tracking.arm_lag_s = 0.15;
        lag.matching = Matching::None;
        let unled = RobotConfig {
            matching: Matching::None,
            ..RobotConfig::default()
        };
        // 1 cm per 0.1 s is 0.1 m/s; led by 0.15 s, 1.5 cm ahead.
        for (cfg, lead) in [(unled, 0.0), (lag, 1.5 * 0.01)] {
            let mut ex = Executor::new(&cfg, Variant::Chest);
            ex.splice(&reach_chunk(0.0), 0.0, &state(0.0));
            for want in [0.01, 0.02] {
                let c = ex.tick(&state(0.0), &arm);
                assert!((x(&c) - want - lead).abs() < 1e-12, "{}", x(&c));
            }
            // A new chunk from the measured hand (still at 0) jumps the waypoints back by
            // 1 cm: the lead stays the chunk's +1.5 cm, not 1.5 × the jump backwards.
            ex.requested();
            ex.splice(&reach_chunk(0.2), 0.2, &state(0.0));
            let c = ex.tick(&state(0.0), &arm);
            assert!((x(&c) - 0.01 - lead).abs() < 1e-12, "{}", x(&c));
        }
        // Two ticks in, the arm has not moved (its measured hand is still at 0): a new chunk
        // from the measurement starts over at 1 cm, from the command it goes on to 3 cm.
        for (anchor, next) in [(HandAnchor::Measured, 0.01), (HandAnchor::Commanded, 0.03)] {
            let cfg = RobotConfig {
                hand_anchor: anchor,
                matching: Matching::None,
                ..RobotConfig::default()
            };
            let mut ex = Executor::new(&cfg, Variant::Chest);
            ex.splice(&reach_chunk(0.0), 0.0, &state(0.0));
            ex.tick(&state(0.0), &arm);
            ex.tick(&state(0.0), &arm);
            ex.requested();
            ex.splice(&reach_chunk(0.2), 0.2, &state(0.0));
            let c = ex.tick(&state(0.0), &arm);
            assert!((x(&c) - next).abs() < 1e-12, "{anchor:?}: {}", x(&c));
        }
    }

    /// A base that has not followed its waypoints: a new chunk rolled from the measured
    /// pose starts over from it, one rolled from the reference goes on from where the base
    /// should have been; with nothing executing, both start from the measurement.
    #[test]
    fn chunks_can_start_from_the_base_reference() {
        let arm = Isometry3::identity();
        for (anchor, next) in [(BaseAnchor::Measured, 0.03), (BaseAnchor::Reference, 0.09)] {
            let cfg = RobotConfig {
                base_anchor: anchor,
                matching: Matching::None,
                ..RobotConfig::default()
            };
            let mut ex = Executor::new(&cfg, Variant::Chest);
            ex.requested();
            ex.splice(&forward_chunk(0.0, 0.0), 0.0, &state(0.0));
            let first = ex.tick(&state(0.0), &arm);
            assert!(
                (first.target.unwrap().base.x_m - 0.03).abs() < 1e-12,
                "{anchor:?}"
            );
            ex.tick(&state(0.0), &arm);
            // The base is still at 0; the plan wanted it at 6 cm.
            ex.requested();
            ex.splice(&forward_chunk(0.0, 0.2), 0.2, &state(0.0));
            let c = ex.tick(&state(0.0), &arm);
            let x = c.target.unwrap().base.x_m;
            assert!((x - next).abs() < 1e-12, "{anchor:?}: {x}");
        }
    }

    /// A chunk carrying its draws is reduced against the plan left when it was requested:
    /// of two draws that walk on at the plan's 3 cm per step and two that stand still, the
    /// walking pair is executed (their mean would step 1.5 cm); the first chunk, with no
    /// plan, executes the mean of all four.
    #[test]
    fn draws_are_reduced_against_the_plan_they_were_requested_in() {
        let cfg = RobotConfig {
            matching: Matching::None,
            ..RobotConfig::default()
        };
        let arm = Isometry3::identity();
        let walk = forward_chunk(0.0, 0.0).actions;
        let stand = vec![Action::hold(1.0); 16];
        let with_draws = |obs_x: f64, t: f64| Chunk {
            draws: vec![stand.clone(), walk.clone(), stand.clone(), walk.clone()],
            ..forward_chunk(obs_x, t)
        };
        let x = |c: Command| c.target.map(|t| t.base.x_m).unwrap_or(f64::NAN);
        let mut ex = Executor::new(&cfg, Variant::Chest);
        ex.requested();
        ex.splice(&with_draws(0.0, 0.0), 0.0, &state(0.0));
        assert!((x(ex.tick(&state(0.0), &arm)) - 0.015).abs() < 1e-12);
        assert_eq!(ex.last_rolled().len(), 17);
        let mut ex = Executor::new(&cfg, Variant::Chest);
        ex.requested();
        ex.splice(&forward_chunk(0.0, 0.0), 0.0, &state(0.0));
        assert!((x(ex.tick(&state(0.0), &arm)) - 0.03).abs() < 1e-12);
        ex.requested();
        ex.splice(&with_draws(0.03, 0.1), 0.1, &state(0.03));
        let next = x(ex.tick(&state(0.03), &arm));
        assert!((next - 0.06).abs() < 1e-12, "{next}");
    }

    /// The temporal ensemble: a chunk standing still spliced into a plan walking 3 cm a
    /// step, half the plan's, walks 1.5 cm a step where the two overlap and goes on at the
    /// same offset past the plan's end (no step back); with weight 0 it stands still.
    #[test]
    fn a_new_chunk_is_blended_with_the_plan_it_overlaps() {
        let arm = Isometry3::identity();
        for (w, second, last) in [(0.0, 0.03, 0.03), (0.5, 0.045, 0.03 + 0.5 * 0.45)] {
            let cfg = RobotConfig {
                matching: Matching::None,
                plan_weight: w,
                ..RobotConfig::default()
            };
            let mut ex = Executor::new(&cfg, Variant::Chest);
            ex.requested();
            ex.splice(&forward_chunk(0.0, 0.0), 0.0, &state(0.0));
            ex.tick(&state(0.03), &arm);
            ex.requested();
            let hold = Chunk {
                actions: vec![Action::hold(1.0); 16],
                ..forward_chunk(0.03, 0.1)
            };
            ex.splice(&hold, 0.1, &state(0.03));
            let xs: Vec<f64> = (0..16)
                .map(|_| ex.tick(&state(0.03), &arm).target.unwrap().base.x_m)
                .collect();
            assert!((xs[0] - second).abs() < 1e-12, "w {w}: {xs:?}");
            // The plan had 15 waypoints left (to 0.48 m); the last one held its offset.
            assert!((xs[15] - last).abs() < 1e-12, "w {w}: {xs:?}");
            assert!(xs.windows(2).all(|p| p[1] >= p[0] - 1e-12), "w {w}: {xs:?}");
        }
    }

    #[test]
    fn runs_dry_into_a_stop_and_asks_for_chunks_in_time() {
        let mut ex = Executor::new(&RobotConfig::default(), Variant::Chest);
        assert!(ex.wants_inference());
        ex.requested();
        assert!(!ex.wants_inference());
        ex.splice(&forward_chunk(0.0, 0.0), 0.0, &state(0.0));
        let hand = Isometry3::identity();
        let mut asked_at = None;
        for k in 0..17 {
            if ex.wants_inference() && asked_at.is_none() {
                asked_at = Some(k);
            }
            let c = ex.tick(&state(0.03 * k as f64), &hand);
            assert_eq!(c.is_stop(), k == 16, "tick {k}");
        }
        // With the 150 ms first estimate: 2 ticks of lead before T_a = 8.
        assert_eq!(asked_at, Some(6));
        assert_eq!(ex.stops(), 1);
        // The stop is immediate: no deceleration ramp.
        let c = ex.tick(&state(0.5), &hand);
        assert_eq!(c.base.v_mps, 0.0);
    }
}
