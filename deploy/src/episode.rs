//! Running episodes: the executor, a robot and a chunk source in a loop, in simulated time
//! (a discrete-event run: a chunk requested at `t` is spliced at the first tick after
//! `t + Δ_in + Δ_net`, as a background thread's chunk would be) or in real time (a 10 Hz
//! control loop on wall-clock deadlines and inference on a background thread). Both produce
//! the same [`EpisodeSummary`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use mumi_kinematics::{Isometry3, Se2};
use mumi_labeling::{Action, State, Variant, delta_state};
use mumi_sim::GoalStatus;
use serde::{Deserialize, Serialize};

use crate::config::{HandAnchor, Mount, RobotConfig};
use crate::error::Error;
use crate::executor::{Chunk, Command, Executor, Splice};
use crate::frames::policy_hand;
use crate::robot::{Outcome, Robot, RobotState, WorldView};
use crate::source::{ChunkSource, Inferred, Obs};

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
}

impl MeanStd {
    /// Of `xs` (zeros when empty).
    pub fn of(xs: impl IntoIterator<Item = f64>) -> Self {
        let v: Vec<f64> = xs.into_iter().collect();
        if v.is_empty() {
            return Self::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Self {
            mean,
            std: var.sqrt(),
        }
    }
}

/// The latency split, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LatencyMs {
    /// Image acquisition Δ_in.
    pub input: MeanStd,
    /// Network inference Δ_net.
    pub network: MeanStd,
    /// Command dispatch Δ_exe.
    pub dispatch: MeanStd,
    /// Δ = Δ_in + Δ_net + Δ_exe.
    pub total: MeanStd,
}

/// One episode's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Every sub-goal reached.
    pub success: bool,
    /// Length, s.
    pub duration_s: f64,
    /// Chunks spliced in.
    pub splices: usize,
    /// Mean `i*`.
    pub i_star_mean: f64,
    /// Standard deviation of `i*`.
    pub i_star_std: f64,
    /// Waypoints dropped per splice (those before `i*`).
    pub dropped_per_splice: f64,
    /// Splices whose first executed base waypoint lies behind the robot.
    pub backward_corrections: usize,
    /// Largest jerk of the commanded forward speed, m/s³.
    pub max_jerk: f64,
    /// RMS base distance to the waypoint commanded one tick before, m.
    pub tracking_rmse_m: f64,
    /// The latency split.
    pub latency_ms: LatencyMs,
    /// Control ticks that started more than 10 % of a period late (real time only).
    pub deadline_misses: usize,
    /// 0.99-quantile of |period − nominal|, ms (real time only; 0 in simulated time).
    pub period_jitter_p99_ms: f64,
    /// Mean time the executor spends splicing a chunk in, ms.
    pub splice_overhead_ms: f64,
    /// Ticks with no waypoint (the base stopped, the arm held).
    pub stop_ticks: usize,
    /// How the episode ended: `success`, `timed_out` or `stopped`.
    pub outcome: String,
    /// The sub-goals (simulated robots): reached when, closest and final distance.
    pub goals: Vec<GoalStatus>,
    /// Why it failed, naming the first sub-goal missed (`None` on success).
    pub failure: Option<String>,
    /// The true base pose at the start, `G`: x, y (m), heading (rad). Simulated robots only
    /// (hardware: `None`): a trial's start is drawn within 10 cm / ±15° of the nominal, and a
    /// failure can be read against where it began.
    #[serde(default)]
    pub start_base: Option<[f64; 3]>,
}

impl EpisodeSummary {
    /// The failure mode: the first sub-goal missed (`timed out before press switch` is
    /// `press switch`), or the outcome when every sub-goal was reached; `None` on success.
    pub fn failure_mode(&self) -> Option<String> {
        if self.success {
            return None;
        }
        Some(match self.goals.iter().find(|g| !g.reached()) {
            Some(g) => g.label.clone(),
            None => self.outcome.clone(),
        })
    }

    /// One line per sub-goal: `✓ grasp book at 9.3 s` / `✗ place book on mat: closest
    /// 7.1 cm, final 7.4 cm`.
    pub fn goal_lines(&self) -> Vec<String> {
        self.goals
            .iter()
            .map(|g| match g.reached_at_s {
                Some(t) if g.missed_closes > 0 => format!(
                    "reached {} at {t:.1} s, after {} close{} on nothing",
                    g.label,
                    g.missed_closes,
                    if g.missed_closes == 1 { "" } else { "s" }
                ),
                Some(t) => format!("reached {} at {t:.1} s", g.label),
                None => format!(
                    "missed {}: closest {:.1} cm, final {:.1} cm",
                    g.label,
                    100.0 * g.closest_m,
                    100.0 * g.distance_m
                ),
            })
            .collect()
    }
}

/// Why an episode that ended with `outcome` and `goals` failed, naming its first missed
/// sub-goal; `None` if it succeeded.
pub fn failure_of(outcome: Outcome, goals: &[GoalStatus]) -> Option<String> {
    if outcome == Outcome::Success {
        return None;
    }
    let how = match outcome {
        Outcome::TimedOut => "timed out",
        Outcome::Stopped => "stopped",
        Outcome::Running | Outcome::Success => "ended",
    };
    Some(match goals.iter().find(|g| !g.reached()) {
        Some(g) => {
            let xyz = |[x, y, z]: [f64; 3]| {
                format!(
                    "{:+.1} ahead, {:+.1} left, {:+.1} up",
                    100.0 * x,
                    100.0 * y,
                    100.0 * z
                )
            };
            let commanded = g
                .command_offset_m
                .map_or(String::new(), |o| format!("; commanded {}", xyz(o)));
            let closed = match (&g.goal, g.closest_closed_m) {
                (mumi_sim::Goal::Grasp { .. }, Some(c)) => {
                    let first = g.closed_offset_m.map_or(String::new(), |o| {
                        format!(" (first close: object {}{commanded})", xyz(o))
                    });
                    let times = match g.missed_closes {
                        0 | 1 => String::new(),
                        n => format!(" {n} times,"),
                    };
                    format!("; closed{times} {:.1} cm away at best{first}", 100.0 * c)
                }
                (mumi_sim::Goal::Grasp { .. }, None) => "; never closed".to_owned(),
                _ => String::new(),
            };
            let in_reach = match (&g.goal, g.least_aperture_in_reach) {
                (mumi_sim::Goal::Grasp { .. }, Some(a)) => format!(
                    "; in reach {:.1} s, the gripper at {a:.2} at its least (holds below {:.2})",
                    g.in_reach_s,
                    mumi_sim::GRASP_APERTURE
                ),
                (mumi_sim::Goal::Grasp { .. }, None) => "; never in reach".to_owned(),
                _ => String::new(),
            };
            let released = match (&g.goal, g.released_offset_m) {
                (mumi_sim::Goal::Place { .. }, Some([x, y, z])) => format!(
                    "; released with the target {:.1} cm off horizontally ({:+.1} ahead, \
                     {:+.1} left), {:+.1} up{commanded}",
                    100.0 * x.hypot(y),
                    100.0 * x,
                    100.0 * y,
                    100.0 * z
                ),
                (mumi_sim::Goal::Place { .. }, None) => "; never released".to_owned(),
                _ => String::new(),
            };
            // A press's reach names the plan's part beside the arm's.
            let planned = match (&g.goal, g.closest_command_offset_m) {
                (mumi_sim::Goal::Press { .. }, Some(o)) => format!("; commanded {}", xyz(o)),
                _ => String::new(),
            };
            let offset = g.closest_offset_m.map_or(String::new(), |[x, y, z]| {
                format!(
                    " (target {:+.1} cm ahead, {:+.1} left, {:+.1} up{planned})",
                    100.0 * x,
                    100.0 * y,
                    100.0 * z
                )
            });
            format!(
                "{how} before {}: closest {:.1} cm{offset}, final {:.1} cm{closed}{in_reach}\
                 {released}",
                g.label,
                100.0 * g.closest_m,
                100.0 * g.distance_m
            )
        }
        None => how.to_owned(),
    })
}

/// Means over episodes (`success` as the success rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Episodes.
    pub episodes: usize,
    /// Share of successful episodes.
    pub success: f64,
    /// Mean length, s.
    pub duration_s: f64,
    /// Mean of the episodes' mean `i*`.
    pub i_star_mean: f64,
    /// Mean of the episodes' `i*` standard deviation.
    pub i_star_std: f64,
    /// Mean dropped waypoints per splice.
    pub dropped_per_splice: f64,
    /// Mean backward corrections per episode.
    pub backward_corrections: f64,
    /// Mean of the episodes' largest jerk.
    pub max_jerk: f64,
    /// Mean tracking RMSE, m.
    pub tracking_rmse_m: f64,
    /// Means of the latency split.
    pub latency_ms: LatencyMs,
    /// Mean deadline misses per episode.
    pub deadline_misses: f64,
    /// Successful episodes.
    pub successes: usize,
    /// The 95 % Wilson score interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Failed episodes by the first sub-goal they missed (`timed out before press switch`
    /// counts under `press switch`), most frequent first.
    pub failure_modes: Vec<(String, usize)>,
    /// For each failure mode, in [`failure_modes`](Self::failure_modes)' order: where its
    /// target lay at the closest approach (the missed sub-goal's
    /// [`closest_offset_m`](GoalStatus::closest_offset_m), body frame). A mean far from
    /// zero against its spread is a systematic miss (a reach that stops short, or passes
    /// to one side), not scatter.
    #[serde(default)]
    pub miss_offsets: Vec<MissOffset>,
    /// For each placement, where its releases put the object against where its target
    /// lay ([`PlacementFit`]), in the order the tasks list their placements.
    #[serde(default)]
    pub placements: Vec<PlacementFit>,
    /// For each grasp (its label, in the order the tasks list them): the episodes that
    /// closed the gripper on nothing at least once before it ([`GoalStatus::missed_closes`]),
    /// and of those the ones whose grasp then held. A policy that retries a missed grasp
    /// recovers some; one that moves on with an empty gripper, none.
    #[serde(default)]
    pub regrasps: Vec<Regrasps>,
}

/// [`Aggregate::regrasps`] of one grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Regrasps {
    /// The grasp (its label, e.g. `grasp tea_bag`).
    pub goal: String,
    /// Episodes whose gripper closed on nothing at least once before the grasp held, or
    /// ever when it never did.
    pub missed: usize,
    /// Of those, the episodes whose grasp then held.
    pub recovered: usize,
}

impl Regrasps {
    /// `grasp tea_bag: 12 episodes closed on nothing first, 5 then grasped it`.
    pub fn describe(&self) -> String {
        format!(
            "{}: {} episode{} closed on nothing first, {} then grasped it",
            self.goal,
            self.missed,
            if self.missed == 1 { "" } else { "s" },
            self.recovered
        )
    }
}

/// [`Aggregate::regrasps`] of `episodes`.
fn regrasps(episodes: &[EpisodeSummary]) -> Vec<Regrasps> {
    let mut out: Vec<Regrasps> = Vec::new();
    for g in episodes.iter().flat_map(|e| &e.goals) {
        if !matches!(g.goal, mumi_sim::Goal::Grasp { .. }) {
            continue;
        }
        let i = match out.iter().position(|r| r.goal == g.label) {
            Some(i) => i,
            None => {
                out.push(Regrasps {
                    goal: g.label.clone(),
                    missed: 0,
                    recovered: 0,
                });
                out.len() - 1
            }
        };
        if g.missed_closes > 0 {
            out[i].missed += 1;
            out[i].recovered += usize::from(g.reached());
        }
    }
    out
}

/// Where a placement's releases put the object against where its target lay, both in the
/// body frame at the release (x forward, y left), over every episode that released the
/// object for it (placed or not). Tells a policy that places where it sees the target
/// from one that places at one point of its body, whose misses are then where its base
/// stood.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementFit {
    /// The placement (its label, e.g. `place book on mat`).
    pub goal: String,
    /// Releases measured: the episodes that released the object for it (the release that
    /// placed it, or the last one), with the base's pose then.
    pub releases: usize,
    /// The target's centre in the body frame at the release: ahead, left, m.
    pub target_in_body_m: [MeanStd; 2],
    /// The released object's centre in the same frame: ahead, left, m.
    pub object_in_body_m: [MeanStd; 2],
    /// Per axis (ahead, left), the least-squares slope of the object's coordinate on the
    /// target's: 1, the release goes where the target is; 0, to one point of the body
    /// whatever the target. `None` with fewer than 3 releases or a target that did not
    /// move on that axis.
    pub follows_target: [Option<f64>; 2],
}

impl PlacementFit {
    /// `41 releases: the object +37.5 ± 2.9 cm ahead, -20.2 ± 3.5 left of the body, the
    /// target +38.2 ± 9.4 cm ahead, -20.7 ± 8.7 left; it follows the target by 0.16 ahead,
    /// 0.18 left (1: …)`.
    pub fn describe(&self) -> String {
        let cm = |m: &[MeanStd; 2]| {
            let [x, y] = m.map(|a| (100.0 * a.mean, 100.0 * a.std));
            format!(
                "{:+.1} ± {:.1} cm ahead, {:+.1} ± {:.1} left",
                x.0, x.1, y.0, y.1
            )
        };
        let slope = |s: Option<f64>| s.map_or("–".to_string(), |s| format!("{s:.2}"));
        format!(
            "{} release{}: the object {} of the body, the target {}; it follows the target by {} ahead, {} left (1: where the target is, 0: one point of the body)",
            self.releases,
            if self.releases == 1 { "" } else { "s" },
            cm(&self.object_in_body_m),
            cm(&self.target_in_body_m),
            slope(self.follows_target[0]),
            slope(self.follows_target[1]),
        )
    }
}

/// The target's and the released object's centres in the body frame at `g`'s last release
/// (ahead, left; m), for a placement that has both a release and its base pose.
fn release_in_body(g: &GoalStatus) -> Option<([f64; 2], [f64; 2])> {
    let mumi_sim::Goal::Place { at_m, .. } = g.goal else {
        return None;
    };
    let [x, y, yaw] = g.event_base?;
    let offset = g.released_offset_m?;
    let body_from_world = Se2::new(x, y, yaw).inverse();
    let t = body_from_world.transform_point(nalgebra::Vector2::new(at_m[0], at_m[1]));
    let target = [t.x, t.y];
    Some((target, [target[0] - offset[0], target[1] - offset[1]]))
}

/// The least-squares slope of `y` on `x`; `None` with fewer than 3 points or no spread.
fn slope(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() < 3 {
        return None;
    }
    let (mx, my) = (
        MeanStd::of(x.iter().copied()),
        MeanStd::of(y.iter().copied()),
    );
    let sxx: f64 = x.iter().map(|a| (a - mx.mean).powi(2)).sum();
    let sxy: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (a - mx.mean) * (b - my.mean))
        .sum();
    (sxx > 1e-12).then(|| sxy / sxx)
}

/// [`Aggregate::placements`] of `episodes`.
fn placements(episodes: &[EpisodeSummary]) -> Vec<PlacementFit> {
    let mut labels: Vec<&str> = Vec::new();
    for g in episodes.iter().flat_map(|e| &e.goals) {
        if matches!(g.goal, mumi_sim::Goal::Place { .. }) && !labels.contains(&g.label.as_str()) {
            labels.push(&g.label);
        }
    }
    labels
        .into_iter()
        .filter_map(|label| {
            let pairs: Vec<([f64; 2], [f64; 2])> = episodes
                .iter()
                .flat_map(|e| &e.goals)
                .filter(|g| g.label == label)
                .filter_map(release_in_body)
                .collect();
            if pairs.is_empty() {
                return None;
            }
            let axis = |k: usize| -> (Vec<f64>, Vec<f64>) {
                pairs.iter().map(|(t, o)| (t[k], o[k])).unzip()
            };
            let [(tx, ox), (ty, oy)] = [axis(0), axis(1)];
            let of = |v: &[f64]| MeanStd::of(v.iter().copied());
            Some(PlacementFit {
                goal: label.to_string(),
                releases: pairs.len(),
                target_in_body_m: [of(&tx), of(&ty)],
                object_in_body_m: [of(&ox), of(&oy)],
                follows_target: [slope(&tx, &ox), slope(&ty, &oy)],
            })
        })
        .collect()
}

/// Where a failure mode's target lay from the relevant point at the closest approach, over
/// the episodes that failed there: body frame (x forward, y left, z up), m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissOffset {
    /// The failure mode (the missed sub-goal's label).
    pub mode: String,
    /// Episodes with an offset.
    pub episodes: usize,
    /// Per axis: ahead, left, up, m.
    pub offset_m: [MeanStd; 3],
    /// The arm's lag at the missed sub-goal's gripper event (a grasp's first close, a
    /// placement's release), over the episodes that had one: the distance between the
    /// target's offset from where the arm was and from where it was commanded to be
    /// ([`GoalStatus::command_offset_m`]), m. Near zero, the miss is the plan's; near the
    /// miss itself, the arm's.
    #[serde(default)]
    pub gripper_lag_m: Option<(usize, MeanStd)>,
}

impl MissOffset {
    /// `+3.1 ± 4.0 cm ahead, +9.2 ± 3.0 left, -5.2 ± 1.5 up`.
    pub fn describe(&self) -> String {
        let [x, y, z] = self.offset_m.map(|a| (100.0 * a.mean, 100.0 * a.std));
        format!(
            "{:+.1} ± {:.1} cm ahead, {:+.1} ± {:.1} left, {:+.1} ± {:.1} up",
            x.0, x.1, y.0, y.1, z.0, z.1
        )
    }

    /// `; the arm 0.5 ± 0.4 cm from its command at 13 gripper events`, or nothing.
    pub fn describe_lag(&self) -> String {
        self.gripper_lag_m.map_or(String::new(), |(n, lag)| {
            format!(
                "; the arm {:.1} ± {:.1} cm from its command at {n} gripper events",
                100.0 * lag.mean,
                100.0 * lag.std
            )
        })
    }
}

/// The arm's lag at `g`'s gripper event (see [`MissOffset::gripper_lag_m`]), m.
fn gripper_lag_of(g: &GoalStatus) -> Option<f64> {
    let measured = match g.goal {
        mumi_sim::Goal::Grasp { .. } => g.closed_offset_m,
        mumi_sim::Goal::Place { .. } => g.released_offset_m,
        mumi_sim::Goal::Press { .. } => None,
    }?;
    let commanded = g.command_offset_m?;
    Some(nalgebra::Vector3::from(measured).metric_distance(&nalgebra::Vector3::from(commanded)))
}

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_963_984_540_054);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

impl Aggregate {
    /// The means of `episodes`.
    pub fn of(episodes: &[EpisodeSummary]) -> Self {
        let m = |f: &dyn Fn(&EpisodeSummary) -> f64| MeanStd::of(episodes.iter().map(f)).mean;
        let l = |f: &dyn Fn(&LatencyMs) -> MeanStd| MeanStd {
            mean: m(&|e| f(&e.latency_ms).mean),
            std: m(&|e| f(&e.latency_ms).std),
        };
        Self {
            episodes: episodes.len(),
            success: m(&|e| if e.success { 1.0 } else { 0.0 }),
            duration_s: m(&|e| e.duration_s),
            i_star_mean: m(&|e| e.i_star_mean),
            i_star_std: m(&|e| e.i_star_std),
            dropped_per_splice: m(&|e| e.dropped_per_splice),
            backward_corrections: m(&|e| e.backward_corrections as f64),
            max_jerk: m(&|e| e.max_jerk),
            tracking_rmse_m: m(&|e| e.tracking_rmse_m),
            latency_ms: LatencyMs {
                input: l(&|x| x.input),
                network: l(&|x| x.network),
                dispatch: l(&|x| x.dispatch),
                total: l(&|x| x.total),
            },
            deadline_misses: m(&|e| e.deadline_misses as f64),
            successes: episodes.iter().filter(|e| e.success).count(),
            success_ci95: wilson95(
                episodes.iter().filter(|e| e.success).count(),
                episodes.len(),
            ),
            failure_modes: failure_modes(episodes),
            miss_offsets: miss_offsets(episodes),
            placements: placements(episodes),
            regrasps: regrasps(episodes),
        }
    }
}

/// [`Aggregate::miss_offsets`] of `episodes`.
fn miss_offsets(episodes: &[EpisodeSummary]) -> Vec<MissOffset> {
    failure_modes(episodes)
        .into_iter()
        .filter_map(|(mode, _)| {
            let missed: Vec<&GoalStatus> = episodes
                .iter()
                .filter(|e| !e.success)
                .filter_map(|e| e.goals.iter().find(|g| !g.reached()))
                .filter(|g| g.label == mode)
                .collect();
            let offsets: Vec<[f64; 3]> = missed.iter().filter_map(|g| g.closest_offset_m).collect();
            let lags: Vec<f64> = missed.iter().filter_map(|g| gripper_lag_of(g)).collect();
            (!offsets.is_empty()).then(|| MissOffset {
                episodes: offsets.len(),
                offset_m: [0, 1, 2].map(|k| MeanStd::of(offsets.iter().map(|o| o[k]))),
                gripper_lag_m: (!lags.is_empty())
                    .then(|| (lags.len(), MeanStd::of(lags.iter().copied()))),
                mode,
            })
        })
        .collect()
}

fn failure_modes(episodes: &[EpisodeSummary]) -> Vec<(String, usize)> {
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for mode in episodes.iter().filter_map(EpisodeSummary::failure_mode) {
        *counts.entry(mode).or_default() += 1;
    }
    let mut v: Vec<(String, usize)> = counts.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    v
}

/// What a run reports as it goes (for Rerun recordings and progress).
#[derive(Debug, Clone)]
pub enum DeployEvent {
    /// The episode starts.
    Start {
        /// The first odometry pose: what the policy's base states are relative to.
        odom_start: Se2,
        /// The hand frame of the states.
        variant: Variant,
        /// The true world, for a simulated robot.
        world: Option<Box<WorldView>>,
    },
    /// A control tick.
    Tick {
        /// Episode time, s.
        t_s: f64,
        /// The robot's state, base relative to the episode's start.
        state: State,
        /// What was commanded.
        command: Command,
        /// The true world after the command was sent, for a simulated robot.
        world: Option<Box<WorldView>>,
    },
    /// A chunk spliced in, with its rolled-out waypoints (base relative to the start),
    /// reported once its first command is dispatched (so its latency split is whole).
    Splice {
        /// Episode time of the splice, s.
        t_s: f64,
        /// What the splice did.
        splice: Splice,
        /// `ŝ_0 … ŝ_H`.
        rolled: Vec<State>,
    },
    /// Images an observation used.
    Images {
        /// Episode time, s.
        t_s: f64,
        /// Chest and hand JPEGs.
        jpegs: [Vec<u8>; 2],
    },
}

/// The policy's state of the robot's: base relative to the episode's first pose, the hand
/// in the variant's frame (the body camera's, or the start's level frame).
fn policy_state(start: &RobotState, now: &RobotState, variant: Variant, mount: &Mount) -> State {
    let base = start.base.between(&now.base);
    let hand = policy_hand(variant, &base, &now.chest_from_hand, mount);
    State {
        base,
        hand_p_m: hand.translation.vector,
        hand_q: hand.rotation,
        gripper: now.gripper,
    }
}

#[allow(clippy::too_many_arguments)]
fn summary(
    ex: &Executor,
    outcome: Outcome,
    goals: Vec<GoalStatus>,
    duration_s: f64,
    misses: usize,
    periods_ms: &[f64],
    overhead_ms: &[f64],
    nominal_ms: f64,
) -> EpisodeSummary {
    let s = ex.splices();
    let i = MeanStd::of(s.iter().map(|s| s.i_star as f64));
    let jitter: Vec<f64> = periods_ms.iter().map(|p| (p - nominal_ms).abs()).collect();
    EpisodeSummary {
        success: outcome == Outcome::Success,
        duration_s,
        splices: s.len(),
        i_star_mean: i.mean,
        i_star_std: i.std,
        dropped_per_splice: MeanStd::of(s.iter().map(|s| s.dropped as f64)).mean,
        backward_corrections: s.iter().filter(|s| s.backward).count(),
        max_jerk: ex.max_jerk(),
        tracking_rmse_m: ex.tracking_rmse_m(),
        latency_ms: LatencyMs {
            input: MeanStd::of(s.iter().map(|s| s.input_ms)),
            network: MeanStd::of(s.iter().map(|s| s.network_ms)),
            dispatch: MeanStd::of(s.iter().map(|s| s.dispatch_ms)),
            total: MeanStd::of(s.iter().map(Splice::total_ms)),
        },
        deadline_misses: misses,
        period_jitter_p99_ms: mumi_kinematics::quantile(&jitter, 0.99).unwrap_or(0.0),
        splice_overhead_ms: MeanStd::of(overhead_ms.iter().copied()).mean,
        stop_ticks: ex.stops(),
        outcome: match outcome {
            Outcome::Success => "success",
            Outcome::TimedOut => "timed_out",
            Outcome::Stopped => "stopped",
            Outcome::Running => "running",
        }
        .into(),
        failure: failure_of(outcome, &goals),
        start_base: None,
        goals,
    }
}

/// What both runners do each tick: read the robot, splice chunks, command.
struct Loop<'a> {
    ex: Executor,
    variant: Variant,
    mount: Mount,
    start: RobotState,
    /// The true base pose at the start (simulated robots).
    start_base: Option<[f64; 3]>,
    prev: Option<State>,
    overhead_ms: Vec<f64>,
    /// A splice's rolled-out chunk, reported after its first dispatch.
    unreported: Option<(f64, Vec<State>)>,
    observe: &'a mut dyn FnMut(&DeployEvent),
}

impl<'a> Loop<'a> {
    fn new(
        robot: &mut dyn Robot,
        cfg: &RobotConfig,
        variant: Variant,
        observe: &'a mut dyn FnMut(&DeployEvent),
    ) -> Result<Self, Error> {
        let start = robot.state()?;
        let world = robot.world();
        let start_base = world
            .as_ref()
            .map(|w| [w.base.x_m, w.base.y_m, w.base.yaw_rad]);
        observe(&DeployEvent::Start {
            odom_start: start.base,
            variant,
            world: world.map(Box::new),
        });
        Ok(Self {
            ex: Executor::new(cfg, variant),
            variant,
            mount: cfg.mount.clone(),
            start,
            start_base,
            prev: None,
            overhead_ms: Vec::new(),
            unreported: None,
            observe,
        })
    }

    /// The robot's state, as the robot and as the policy sees it, with `Δs_{t-1}`.
    fn sense(&mut self, robot: &mut dyn Robot) -> Result<(RobotState, State, Action), Error> {
        let rs = robot.state()?;
        // With `HandAnchor::Target` the policy observes the arm's setpoint.
        let seen = match (self.ex.config().hand_anchor, self.ex.commanded_hand()) {
            (HandAnchor::Target, Some(target)) => RobotState {
                chest_from_hand: target,
                ..rs
            },
            _ => rs,
        };
        let s = policy_state(&self.start, &seen, self.variant, &self.mount);
        let delta = match &self.prev {
            Some(p) => delta_state(p, &s, self.ex.config().dt_s()),
            None => Action::hold(s.gripper),
        };
        Ok((rs, s, delta))
    }

    fn splice(&mut self, chunk: &Chunk, now: f64, s: &State) {
        let t = Instant::now();
        self.ex.splice(chunk, now, s);
        self.overhead_ms.push(t.elapsed().as_secs_f64() * 1e3);
        self.unreported = Some((now, self.ex.last_rolled().to_vec()));
    }

    /// The tick's command, sent.
    fn act(
        &mut self,
        robot: &mut dyn Robot,
        now: f64,
        rs: &RobotState,
        s: State,
    ) -> Result<(), Error> {
        let command = self.ex.tick(&s, &rs.chest_from_hand);
        let dispatch = robot.send(&command)?;
        self.ex.dispatched(dispatch);
        if let Some((t_s, rolled)) = self.unreported.take()
            && let Some(splice) = self.ex.splices().last()
        {
            (self.observe)(&DeployEvent::Splice {
                t_s,
                splice: *splice,
                rolled,
            });
        }
        (self.observe)(&DeployEvent::Tick {
            t_s: now,
            state: s,
            command,
            world: robot.world().map(Box::new),
        });
        self.prev = Some(s);
        Ok(())
    }

    fn summary(
        &self,
        robot: &dyn Robot,
        outcome: Outcome,
        duration_s: f64,
        misses: usize,
        periods_ms: &[f64],
    ) -> EpisodeSummary {
        let nominal_ms = self.ex.config().dt_s() * 1e3;
        EpisodeSummary {
            start_base: self.start_base,
            ..summary(
                &self.ex,
                outcome,
                robot.world().map(|w| w.goals).unwrap_or_default(),
                duration_s,
                misses,
                periods_ms,
                &self.overhead_ms,
                nominal_ms,
            )
        }
    }
}

/// Runs one episode in simulated time until the robot's outcome is decided or `max_s`.
pub fn run_simulated(
    robot: &mut dyn Robot,
    source: &mut dyn ChunkSource,
    cfg: &RobotConfig,
    max_s: f64,
    observe: &mut dyn FnMut(&DeployEvent),
) -> Result<EpisodeSummary, Error> {
    let dt = cfg.dt_s();
    let mut lp = Loop::new(robot, cfg, source.variant(), observe)?;
    let mut inflight: Option<(f64, Chunk)> = None;
    let mut k = 0u64;
    let outcome = loop {
        let now = k as f64 * dt;
        let (rs, s, delta) = lp.sense(robot)?;
        if inflight
            .as_ref()
            .is_some_and(|(ready, _)| *ready <= now + 1e-9)
            && let Some((_, chunk)) = inflight.take()
        {
            lp.splice(&chunk, now, &s);
        }
        if lp.ex.wants_inference() {
            let (images, input_s) = if source.needs_images() {
                let (jpegs, input_s) = robot.images()?;
                (lp.observe)(&DeployEvent::Images {
                    t_s: now,
                    jpegs: jpegs.clone(),
                });
                (Some(jpegs), input_s)
            } else {
                (None, robot.input_s())
            };
            let obs = Obs {
                t_s: now,
                state: s,
                delta_state: delta,
                images,
            };
            let Inferred {
                actions,
                draws,
                network_s,
            } = source.infer_with_draws(&obs)?;
            lp.ex.requested();
            if !actions.is_empty() && network_s.is_finite() {
                inflight = Some((
                    now + input_s + network_s,
                    Chunk {
                        obs_time_s: now,
                        obs_state: s,
                        actions,
                        draws,
                        input_s,
                        network_s,
                    },
                ));
            }
        }
        lp.act(robot, now, &rs, s)?;
        robot.advance(dt)?;
        k += 1;
        let o = robot.outcome();
        if o != Outcome::Running {
            break o;
        }
        if now + dt >= max_s {
            break Outcome::TimedOut;
        }
    };
    Ok(lp.summary(robot, outcome, k as f64 * dt, 0, &[]))
}

/// Keep-alive sends per control tick in real time: 5 at 10 Hz is the Tracer's 50 Hz.
pub const KEEPALIVE_PER_TICK: usize = 5;

/// A request to the inference thread.
struct Request {
    obs: Obs,
    input_s: f64,
}

/// The inference thread: answers requests in order; a source's stated network time is
/// waited out when longer than the computation; a stalled source never answers.
fn inference_worker(
    mut source: Box<dyn ChunkSource>,
    requests: mpsc::Receiver<Request>,
    results: mpsc::Sender<Result<Option<Chunk>, Error>>,
) {
    for req in requests {
        let t = Instant::now();
        let out = source.infer_with_draws(&req.obs).map(|inferred| {
            let Inferred {
                actions,
                draws,
                network_s,
            } = inferred;
            if actions.is_empty() || !network_s.is_finite() {
                return None;
            }
            let spent = t.elapsed().as_secs_f64();
            if network_s > spent {
                std::thread::sleep(Duration::from_secs_f64(network_s - spent));
            }
            Some(Chunk {
                obs_time_s: req.obs.t_s,
                obs_state: req.obs.state,
                actions,
                draws,
                input_s: req.input_s,
                network_s: network_s.max(spent),
            })
        });
        if results.send(out).is_err() {
            break;
        }
    }
}

fn sleep_until(at: Instant) {
    let now = Instant::now();
    if at > now {
        std::thread::sleep(at - now);
    }
}

/// Runs one episode in real time: ticks on wall-clock deadlines of the control period,
/// inference on a background thread, the base's keep-alive between ticks. Stops at the
/// robot's outcome or after `max_s`. An error, or `stop` raised (the operator's emergency
/// stop, e.g. from Ctrl-C), stops the robot at once (`Robot::emergency_stop`).
pub fn run_realtime(
    robot: &mut dyn Robot,
    source: Box<dyn ChunkSource>,
    cfg: &RobotConfig,
    max_s: f64,
    stop: &AtomicBool,
    observe: &mut dyn FnMut(&DeployEvent),
) -> Result<EpisodeSummary, Error> {
    let dt = cfg.dt_s();
    let needs_images = source.needs_images();
    let variant = source.variant();
    let (req_tx, req_rx) = mpsc::channel::<Request>();
    let (res_tx, res_rx) = mpsc::channel();
    let worker = std::thread::spawn(move || inference_worker(source, req_rx, res_tx));
    let mut lp = Loop::new(robot, cfg, variant, observe)?;
    let (mut misses, mut periods) = (0usize, Vec::new());
    let t0 = Instant::now();
    let mut last_tick: Option<Instant> = None;
    let mut k = 0u64;
    let result = (|| -> Result<Outcome, Error> {
        loop {
            let deadline = t0 + Duration::from_secs_f64(k as f64 * dt);
            sleep_until(deadline);
            let woke = Instant::now();
            if woke.duration_since(deadline).as_secs_f64() > 0.1 * dt {
                misses += 1;
            }
            if let Some(l) = last_tick {
                periods.push(woke.duration_since(l).as_secs_f64() * 1e3);
            }
            last_tick = Some(woke);
            let now = woke.duration_since(t0).as_secs_f64();
            if stop.load(Ordering::SeqCst) {
                robot.emergency_stop()?;
                return Ok(Outcome::Stopped);
            }
            let (rs, s, delta) = lp.sense(robot)?;
            while let Ok(r) = res_rx.try_recv() {
                if let Some(chunk) = r? {
                    lp.splice(&chunk, now, &s);
                }
            }
            if lp.ex.wants_inference() {
                let t = Instant::now();
                let images = if needs_images {
                    Some(robot.images()?.0)
                } else {
                    None
                };
                let input_s = if needs_images {
                    t.elapsed().as_secs_f64()
                } else {
                    robot.input_s()
                };
                let obs = Obs {
                    t_s: now,
                    state: s,
                    delta_state: delta,
                    images,
                };
                lp.ex.requested();
                req_tx
                    .send(Request { obs, input_s })
                    .map_err(|_| Error::Robot {
                        reason: "the inference thread stopped".into(),
                    })?;
            }
            lp.act(robot, now, &rs, s)?;
            // Between ticks: the base's keep-alive at the command rate.
            let sub = KEEPALIVE_PER_TICK;
            for j in 1..=sub {
                robot.advance(dt / sub as f64)?;
                if j < sub {
                    sleep_until(deadline + Duration::from_secs_f64(dt * j as f64 / sub as f64));
                    robot.keepalive(cfg.limits.watchdog_s)?;
                }
            }
            k += 1;
            let o = robot.outcome();
            if o != Outcome::Running {
                return Ok(o);
            }
            if now + dt >= max_s {
                return Ok(Outcome::TimedOut);
            }
        }
    })();
    drop(req_tx);
    let _ = worker.join();
    match result {
        Ok(outcome) => Ok(lp.summary(robot, outcome, t0.elapsed().as_secs_f64(), misses, &periods)),
        Err(e) => {
            let _ = robot.emergency_stop();
            Err(e)
        }
    }
}

/// The hand pose of a state as an isometry (for recordings).
pub fn hand_pose(s: &State) -> Isometry3<f64> {
    Isometry3::from_parts(s.hand_p_m.into(), s.hand_q)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10-s episode of `goals`, a success when all are reached.
    fn episode(goals: Vec<GoalStatus>) -> EpisodeSummary {
        let success = goals.iter().all(GoalStatus::reached);
        EpisodeSummary {
            success,
            duration_s: 10.0,
            splices: 1,
            i_star_mean: 1.0,
            i_star_std: 0.0,
            dropped_per_splice: 0.0,
            backward_corrections: 0,
            max_jerk: 0.0,
            tracking_rmse_m: 0.0,
            latency_ms: LatencyMs::default(),
            deadline_misses: 0,
            period_jitter_p99_ms: 0.0,
            splice_overhead_ms: 0.0,
            stop_ticks: 0,
            outcome: if success { "success" } else { "timed_out" }.into(),
            goals,
            failure: None,
            start_base: None,
        }
    }

    /// A grasp that held after closes on nothing says so, and the aggregate counts the
    /// episodes that missed a close and those of them that grasped after.
    #[test]
    fn grasps_after_a_missed_close_are_counted() {
        let grasp = |reached: bool, missed_closes: usize| GoalStatus {
            reached_at_s: reached.then_some(9.0),
            missed_closes,
            ..GoalStatus::pending(mumi_sim::Goal::Grasp {
                object: "tea_bag".into(),
            })
        };
        let e = episode(vec![grasp(true, 2)]);
        assert_eq!(
            e.goal_lines(),
            ["reached grasp tea_bag at 9.0 s, after 2 closes on nothing"]
        );
        assert_eq!(
            episode(vec![grasp(true, 0)]).goal_lines(),
            ["reached grasp tea_bag at 9.0 s"]
        );
        let all = [
            e,
            episode(vec![grasp(true, 0)]),
            episode(vec![grasp(false, 1)]),
            episode(vec![grasp(true, 1)]),
            episode(vec![grasp(false, 0)]),
        ];
        let [r] = Aggregate::of(&all).regrasps.try_into().unwrap();
        assert_eq!((r.missed, r.recovered), (3, 2));
        assert_eq!(
            r.describe(),
            "grasp tea_bag: 3 episodes closed on nothing first, 2 then grasped it"
        );
    }

    /// A missed grasp says whether the gripper closed, and how near; other goals do not.
    #[test]
    fn a_missed_grasp_names_how_near_the_gripper_closed() {
        let status = |goal: mumi_sim::Goal, closed: Option<f64>| GoalStatus {
            closest_m: 0.05,
            distance_m: 0.4,
            closest_closed_m: closed,
            ..GoalStatus::pending(goal)
        };
        let grasp = || mumi_sim::Goal::Grasp {
            object: "tea_bag".into(),
        };
        let f = |g: GoalStatus| failure_of(Outcome::TimedOut, &[g]).unwrap();
        assert_eq!(
            f(status(grasp(), None)),
            "timed out before grasp tea_bag: closest 5.0 cm, final 40.0 cm; never closed; never \
             in reach"
        );
        assert!(
            f(status(grasp(), Some(0.072)))
                .ends_with("; closed 7.2 cm away at best; never in reach")
        );
        let three = GoalStatus {
            missed_closes: 3,
            ..status(grasp(), Some(0.072))
        };
        assert!(f(three).ends_with("; closed 3 times, 7.2 cm away at best; never in reach"));
        // At the bag for 1.5 s with the gripper never below 0.93: a close that never came.
        let open_at_it = GoalStatus {
            in_reach_s: 1.5,
            least_aperture_in_reach: Some(0.93),
            ..status(grasp(), None)
        };
        assert!(f(open_at_it).ends_with(
            "; never closed; in reach 1.5 s, the gripper at 0.93 at its least (holds below 0.50)"
        ));
        let high_close = GoalStatus {
            closed_offset_m: Some([0.01, 0.02, -0.04]),
            command_offset_m: Some([0.0, 0.0, -0.01]),
            ..status(grasp(), Some(0.05))
        };
        assert!(f(high_close).ends_with(
            "; closed 5.0 cm away at best (first close: object +1.0 ahead, +2.0 left, -4.0 up; \
             commanded +0.0 ahead, +0.0 left, -1.0 up); never in reach"
        ));
        let press = mumi_sim::Goal::Press {
            name: "switch".into(),
            at_m: [0.0; 3],
            tolerance_m: 0.025,
        };
        assert!(f(status(press.clone(), None)).ends_with("final 40.0 cm"));
        let short = GoalStatus {
            closest_offset_m: Some([0.12, -0.03, 0.0]),
            ..status(press.clone(), None)
        };
        assert!(f(short).contains("closest 5.0 cm (target +12.0 cm ahead, -3.0 left, +0.0 up)"),);
        // With the commanded grip point: the plan stopped 11 cm short, the arm 1 cm more.
        let planned_short = GoalStatus {
            closest_offset_m: Some([0.12, -0.03, 0.0]),
            held_offset_m: None,
            closest_command_offset_m: Some([0.11, -0.03, 0.0]),
            ..status(press, None)
        };
        assert!(f(planned_short).contains(
            "(target +12.0 cm ahead, -3.0 left, +0.0 up; commanded +11.0 ahead, -3.0 left, +0.0 up)"
        ));
        let place = mumi_sim::Goal::Place {
            object: "tea_bag".into(),
            onto: "cup".into(),
            at_m: [0.0; 3],
            tolerance_m: 0.035,
            height_tolerance_m: 0.08,
        };
        assert!(f(status(place.clone(), None)).ends_with("; never released"));
        let high = GoalStatus {
            released_offset_m: Some([0.03, -0.04, -0.12]),
            ..status(place.clone(), None)
        };
        assert!(f(high).ends_with(
            "; released with the target 5.0 cm off horizontally (+3.0 ahead, -4.0 left), -12.0 up"
        ));
        let lagging = GoalStatus {
            released_offset_m: Some([0.03, -0.04, -0.12]),
            command_offset_m: Some([0.01, 0.0, -0.02]),
            ..status(place, None)
        };
        assert!(f(lagging).ends_with("-12.0 up; commanded +1.0 ahead, +0.0 left, -2.0 up"));
    }

    /// The failures' offsets are averaged per failure mode; successes and other modes do
    /// not count.
    #[test]
    fn the_aggregate_says_where_each_failure_modes_target_lay() {
        let goal = |label: &str, reached: bool, offset: [f64; 3]| GoalStatus {
            label: label.into(),
            reached_at_s: reached.then_some(1.0),
            closest_m: 0.1,
            distance_m: 0.2,
            closest_offset_m: Some(offset),
            ..GoalStatus::pending(mumi_sim::Goal::Grasp {
                object: label.into(),
            })
        };
        // The first closed 3 cm above where the arm was commanded: a lag of 3 cm.
        let lagging = GoalStatus {
            closed_offset_m: Some([0.02, 0.10, -0.04]),
            command_offset_m: Some([0.02, 0.10, -0.01]),
            ..goal("a", false, [0.02, 0.10, -0.04])
        };
        let episodes = [
            episode(vec![lagging]),
            episode(vec![goal("a", false, [0.04, 0.06, -0.06])]),
            episode(vec![goal("a", true, [0.0; 3]), goal("b", false, [0.5; 3])]),
            episode(vec![goal("a", true, [0.9; 3])]),
        ];
        let g = Aggregate::of(&episodes);
        assert_eq!(g.failure_modes, [("a".into(), 2), ("b".into(), 1)]);
        let a = &g.miss_offsets[0];
        assert_eq!((a.mode.as_str(), a.episodes), ("a", 2));
        let mean = a.offset_m.map(|m| m.mean);
        for (m, want) in mean.iter().zip([0.03, 0.08, -0.05]) {
            assert!((m - want).abs() < 1e-12, "{mean:?}");
        }
        assert!((a.offset_m[1].std - 0.02).abs() < 1e-12);
        assert_eq!(
            a.describe(),
            "+3.0 ± 1.0 cm ahead, +8.0 ± 2.0 left, -5.0 ± 1.0 up"
        );
        let (n, lag) = a.gripper_lag_m.expect("one gripper event");
        assert_eq!(n, 1);
        assert!((lag.mean - 0.03).abs() < 1e-12, "{lag:?}");
        assert!(
            a.describe_lag().starts_with("; the arm 3.0 ± "),
            "{}",
            a.describe_lag()
        );
        assert_eq!(g.miss_offsets[1].mode, "b");
        assert_eq!(g.miss_offsets[1].describe_lag(), "");
    }

    /// Releases at one point of the body follow the target by 0; releases on the target
    /// by 1; episodes without a release do not count.
    #[test]
    fn the_aggregate_says_whether_placements_follow_their_target() {
        let at_m = [2.0, -1.0, 0.8];
        let place = |base: [f64; 3], object_in_body: [f64; 2]| {
            let body_from_world = Se2::new(base[0], base[1], base[2]).inverse();
            let t = body_from_world.transform_point(nalgebra::Vector2::new(at_m[0], at_m[1]));
            GoalStatus {
                event_base: Some(base),
                released_offset_m: Some([t.x - object_in_body[0], t.y - object_in_body[1], -0.02]),
                ..GoalStatus::pending(mumi_sim::Goal::Place {
                    object: "book".into(),
                    onto: "mat".into(),
                    at_m,
                    tolerance_m: 0.05,
                    height_tolerance_m: 0.05,
                })
            }
        };
        let bases = [
            [1.9, -0.6, -1.2],
            [1.8, -0.55, -1.1],
            [2.0, -0.5, -1.3],
            [1.85, -0.62, -1.25],
        ];
        // Always 38 cm ahead and 20 cm right of the body, wherever the mat is.
        let fixed: Vec<EpisodeSummary> = bases
            .iter()
            .map(|&b| episode(vec![place(b, [0.38, -0.20])]))
            .chain([episode(vec![GoalStatus::pending(mumi_sim::Goal::Grasp {
                object: "book".into(),
            })])])
            .collect();
        let g = Aggregate::of(&fixed);
        let [p] = g.placements.as_slice() else {
            panic!("{:?}", g.placements)
        };
        assert_eq!((p.goal.as_str(), p.releases), ("place book on mat", 4));
        assert!((p.object_in_body_m[0].mean - 0.38).abs() < 1e-12);
        assert!(p.object_in_body_m[1].std < 1e-12 && p.target_in_body_m[1].std > 0.01);
        for s in p.follows_target {
            assert!(s.unwrap().abs() < 1e-9, "{s:?}");
        }
        assert!(
            p.describe().starts_with(
                "4 releases: the object +38.0 ± 0.0 cm ahead, -20.0 ± 0.0 left of the body"
            ),
            "{}",
            p.describe()
        );
        // On the mat from every stand.
        let on_target: Vec<EpisodeSummary> = bases
            .iter()
            .map(|&b| {
                let body_from_world = Se2::new(b[0], b[1], b[2]).inverse();
                let t = body_from_world.transform_point(nalgebra::Vector2::new(at_m[0], at_m[1]));
                episode(vec![place(b, [t.x, t.y])])
            })
            .collect();
        for s in Aggregate::of(&on_target).placements[0].follows_target {
            assert!((s.unwrap() - 1.0).abs() < 1e-9, "{s:?}");
        }
        // Too few releases for a slope.
        let two = Aggregate::of(&fixed[..2]);
        assert_eq!(two.placements[0].follows_target, [None, None]);
    }

    #[test]
    fn wilson_intervals_match_known_values() {
        // 45 of 50: the textbook interval (0.786, 0.957).
        let [lo, hi] = wilson95(45, 50);
        assert!(
            (lo - 0.7864).abs() < 1e-3 && (hi - 0.9565).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-3, "{hi}");
        let [lo, hi] = wilson95(20, 20);
        assert!((lo - 0.8389).abs() < 1e-3 && hi == 1.0, "{lo}");
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
    }
}
