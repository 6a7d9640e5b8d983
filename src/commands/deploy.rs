use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use mumi_catalog::{At, Catalog};
use mumi_deploy::{
    Aggregate, ChunkSource, DeployEvent, DryRun, EpisodeRecorder, EpisodeSummary, LearnedPolicy,
    Matching, PlannedEpisode, ReplayLabels, ReplayPolicy, Robot, RobotConfig, Shadowed,
    SimEpisodes, plan_replays, plan_trials, replay_sessions, rig_of_run,
};
use mumi_sim::{RigConfig, Task};
use mumi_training::{OfflineMetrics, PoseErrors, RunInfo};

use super::NetworkArgs;
use serde::Serialize;

/// Run a policy closed loop: on the simulated mobile manipulator, or on the AgileX Tracer
/// 2.0 + Piper over SocketCAN.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    target: Target,
}

#[derive(Debug, clap::Subcommand)]
enum Target {
    /// Episodes on the simulated robot (simulated time unless --realtime), with a summary.
    Sim(SimArgs),
    /// The AgileX robot. With --dry-run the loop closes on the simulated robot in real time
    /// and every frame the robot would get is written to a candump log.
    Robot(RobotArgs),
}

#[derive(Debug, clap::Args)]
struct PolicyArgs {
    /// A trained run folder.
    #[arg(long, conflicts_with = "policy")]
    run: Option<PathBuf>,
    /// A further trained run in an ensemble with --run (repeat for more): each run samples
    /// its chunk every observation and the mean is executed. Runs of one recipe trained with
    /// other seeds differ; their mean keeps what they agree on.
    #[arg(long, requires = "run")]
    ensemble: Vec<PathBuf>,
    /// `replay:SESSION`: a catalog session replayed in its own scene through its recorded
    /// states (SESSION: its id or a unique prefix); `replay:all`: every accepted session of
    /// the label set (of --task, when given), one episode each.
    #[arg(long)]
    policy: Option<String>,
    /// Catalog root (for replay).
    #[arg(long)]
    catalog: Option<PathBuf>,
    /// Label set to replay (default: `--shadow`'s, or the catalog's only one).
    #[arg(long)]
    labels: Option<String>,
    /// End-to-end latency Δ, ms, split as the robot config's `latency` table splits it (the
    /// paper's robot by default: 33 ms image input, 22 ms dispatch, the rest network); a
    /// learned policy's chunks take its own measured time otherwise.
    #[arg(long, allow_negative_numbers = true)]
    latency_ms: Option<f64>,
    #[command(flatten)]
    network: NetworkArgs,
}

#[derive(Debug, clap::Args)]
struct SimArgs {
    #[command(flatten)]
    policy: PolicyArgs,
    /// Task (default: the replayed session's, or the run's when it was trained on one).
    #[arg(long, value_enum)]
    task: Option<Task>,
    /// Episodes, each a trial of its own seed: the scene drawn by the protocol (objects
    /// reset by hand, ±2 cm, ±5°), the start randomised (10 cm, ±15°). A replay of one
    /// session repeats it.
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Chunk splicing: state (eq. 6), by time, or none (from the chunk's first action).
    #[arg(long, value_enum, default_value_t = Matching::State)]
    matching: Matching,
    /// Waypoints executed per chunk before the next is due, `T_a` (default: the robot
    /// config's, the paper's 8). At or below the latency in ticks, the next inference starts
    /// as soon as the last returns.
    #[arg(long)]
    executed: Option<usize>,
    /// Seed of the first episode (then +1 each).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Robot config TOML (limits, tracking, mount; defaults otherwise).
    #[arg(long)]
    robot_config: Option<PathBuf>,
    /// Run on wall-clock deadlines with inference on a background thread.
    #[arg(long)]
    realtime: bool,
    /// Episode time limit, s (a replay also ends 3 s after its session).
    #[arg(long, default_value_t = 120.0)]
    max_s: f64,
    /// Start pose randomisation radius, m (default: §V-A's 0.10 for a run, 0 for a replay,
    /// which starts where its demonstration did).
    #[arg(long, allow_negative_numbers = true)]
    start_jitter_m: Option<f64>,
    /// Start heading randomisation, degrees (default: 15 for a run, 0 for a replay).
    #[arg(long, allow_negative_numbers = true)]
    start_jitter_deg: Option<f64>,
    /// Rerun recording: every episode in the room frame on a sim_time timeline (robot,
    /// hand, objects, goals, chunks, executed paths, cameras, latency split).
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Tick-by-tick trace, JSON Lines: every control tick (the true base, grip point,
    /// commanded grip point and objects in the room frame, the gripper and its command) and
    /// every splice (i*, latency split), each line naming its episode.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Summary JSON: {"episodes": [...], "aggregate": {...}}.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// A trained run asked every observation of the replays beside them, its chunks never
    /// executed: its errors against the replay's chunk (the demonstration, led from where
    /// the robot is), as `mumi eval offline` measures them, on the robot's own cameras and
    /// state (simulated time; with `--policy replay:…`; the sampler flags apply to it).
    #[arg(long, requires = "policy", conflicts_with = "realtime")]
    shadow: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct RobotArgs {
    /// A trained run folder.
    #[arg(long)]
    run: PathBuf,
    /// A further trained run in an ensemble with --run (repeat for more): each run samples
    /// its chunk every observation and the mean is executed. Runs of one recipe trained with
    /// other seeds differ; their mean keeps what they agree on.
    #[arg(long, requires = "run")]
    ensemble: Vec<PathBuf>,
    /// The base's CAN interface (500 kbit/s).
    #[arg(long)]
    base_can: String,
    /// The arm's CAN interface (1 Mbit/s).
    #[arg(long)]
    arm_can: String,
    /// The body (chest) camera: a V4L2 index (`0`), a device or file path, an image
    /// sequence (`chest_%04d.jpg`) or a stream URL.
    #[arg(long, required_unless_present = "dry_run")]
    chest_camera: Option<String>,
    /// The wrist (hand) camera, as --chest-camera.
    #[arg(long, required_unless_present = "dry_run")]
    hand_camera: Option<String>,
    /// Close the loop on the simulated robot; send nothing to a bus.
    #[arg(long, requires = "candump")]
    dry_run: bool,
    /// With --dry-run: write every frame to this candump log (`(sec.usec) IFACE ID#HEX`).
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Task of the dry run's simulated room.
    #[arg(long, value_enum, default_value_t = Task::TurnOffTheLight)]
    task: Task,
    /// Robot config TOML.
    #[arg(long)]
    robot_config: Option<PathBuf>,
    /// Stop after this long, s.
    #[arg(long, default_value_t = 120.0)]
    max_s: f64,
    #[command(flatten)]
    network: NetworkArgs,
    /// Summary JSON.
    #[arg(long)]
    summary: Option<PathBuf>,
}

/// The operator's emergency stop: raised by Ctrl-C (SIGINT) or SIGTERM, read by the
/// real-time loop every tick.
fn estop() -> &'static AtomicBool {
    static STOP: AtomicBool = AtomicBool::new(false);
    static INSTALL: std::sync::Once = std::sync::Once::new();
    INSTALL.call_once(|| {
        if let Err(e) = ctrlc::set_handler(|| {
            eprintln!("emergency stop");
            STOP.store(true, Ordering::SeqCst);
        }) {
            tracing::warn!("no Ctrl-C emergency stop: {e}");
        }
    });
    &STOP
}

#[derive(Serialize)]
struct Episode<'a> {
    task: &'a str,
    seed: u64,
    /// The replayed session, for a replay.
    #[serde(skip_serializing_if = "Option::is_none")]
    session: Option<String>,
    matching: &'a str,
    /// `T_a`: waypoints executed per chunk before the next was due.
    executed: usize,
    #[serde(flatten)]
    summary: &'a EpisodeSummary,
}

#[derive(Serialize)]
struct Report<'a> {
    episodes: Vec<Episode<'a>>,
    aggregate: Aggregate,
    /// `--shadow`'s errors against the replays, over every episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    shadow: Option<OfflineMetrics>,
    /// Set when the emergency stop cut the run short: the episode it interrupted (listed
    /// with outcome `stopped`, left out of the aggregate) and the episodes not run.
    #[serde(skip_serializing_if = "Option::is_none")]
    interrupted: Option<Interrupted>,
}

#[derive(Serialize, Clone, Copy)]
struct Interrupted {
    episode: usize,
    not_run: usize,
}

/// The aggregate of the episodes that ran to their end (an emergency stop's is left out).
fn aggregate_of_finished(summaries: &[EpisodeSummary]) -> Aggregate {
    let finished: Vec<EpisodeSummary> = summaries
        .iter()
        .filter(|s| s.outcome != "stopped")
        .cloned()
        .collect();
    Aggregate::of(&finished)
}

/// The error an interrupted run exits with, after its summary is written.
fn interrupted_error(i: Interrupted) -> anyhow::Error {
    anyhow::anyhow!(
        "emergency stop: episode {} interrupted and {} not run (the summary leaves them out of its aggregate)",
        i.episode,
        i.not_run
    )
}

fn robot_config(path: Option<&PathBuf>) -> anyhow::Result<RobotConfig> {
    Ok(match path {
        Some(p) => RobotConfig::from_file(p)?,
        None => RobotConfig::default(),
    })
}

/// The label set to replay: `--labels`, or the catalog's only one.
fn replay_label_set(a: &PolicyArgs, root: &Path) -> anyhow::Result<String> {
    if let Some(l) = &a.labels {
        return Ok(l.clone());
    }
    let cat = Catalog::open_existing(root).with_context(|| format!("opening catalog {root:?}"))?;
    let sets = cat.label_sets(&At::Latest)?;
    match sets.as_slice() {
        [one] => Ok(one.clone()),
        [] => bail!("catalog {root:?} has no label set: `mumi label` first"),
        many => bail!("catalog {root:?} has label sets {many:?}: pick one with --labels"),
    }
}

/// The robot config of `path` (defaults otherwise) with `--latency-ms`'s total split as
/// its latency table splits it.
fn robot_config_with(
    path: Option<&PathBuf>,
    latency_ms: Option<f64>,
) -> anyhow::Result<RobotConfig> {
    let mut cfg = robot_config(path)?;
    if let Some(ms) = latency_ms {
        cfg.latency = cfg
            .latency
            .with_total_s(ms * 1e-3)
            .context("--latency-ms")?;
    }
    Ok(cfg)
}

/// The learned policy of `run`, in an ensemble with the runs of `ensemble`, each loaded as
/// `network` says; with `network_s`, its chunks take that long (its own measured time
/// otherwise).
fn learned(
    run: &Path,
    ensemble: &[PathBuf],
    network: &NetworkArgs,
    network_s: Option<f64>,
    cfg: &RobotConfig,
) -> anyhow::Result<LearnedPolicy> {
    let mut policy = LearnedPolicy::of_run(run, network.load(run)?, network_s, cfg)
        .with_context(|| format!("deploying run {run:?}"))?;
    for member in ensemble {
        policy = policy
            .with_member(member, network.load(member)?, cfg)
            .with_context(|| format!("deploying run {member:?} in an ensemble with {run:?}"))?;
    }
    Ok(policy)
}

fn print_episode(i: usize, what: &str, s: &EpisodeSummary) {
    println!(
        "episode {i} ({what}): {} in {:.1} s; {} splices, i* {:.2} ± {:.2}, {} backward; latency {:.0} ms \
         (input {:.0}, network {:.0}, dispatch {:.0}); tracking {:.3} m",
        if s.success { "success" } else { "failure" },
        s.duration_s,
        s.splices,
        s.i_star_mean,
        s.i_star_std,
        s.backward_corrections,
        s.latency_ms.total.mean,
        s.latency_ms.input.mean,
        s.latency_ms.network.mean,
        s.latency_ms.dispatch.mean,
        s.tracking_rmse_m
    );
    for line in s.goal_lines() {
        println!("  {line}");
    }
    if let Some(f) = &s.failure {
        println!("  failure: {f}");
    }
}

fn write_summary(path: Option<&PathBuf>, report: &Report) -> anyhow::Result<()> {
    if let Some(p) = path {
        std::fs::write(p, serde_json::to_string_pretty(report)?)
            .with_context(|| format!("writing {p:?}"))?;
    }
    Ok(())
}

/// What the episodes run: a trained run's policy, or a catalog's demonstrations replayed.
enum Episodes {
    Learned {
        run: PathBuf,
        policy: Box<LearnedPolicy>,
    },
    Replay {
        root: PathBuf,
        label_set: String,
    },
}

/// `--episodes` trials of the run's task (of `--task`, or the one it was trained on), in
/// scenes drawn by the protocol at the camera size it was trained at.
fn trials_of_run(
    a: &SimArgs,
    run: &Path,
    task_arg: Option<Task>,
    cfg: &RobotConfig,
    rig: &mut RigConfig,
) -> anyhow::Result<(Vec<PlannedEpisode>, Episodes)> {
    let p = &a.policy;
    let info = RunInfo::read(run).with_context(|| format!("reading run {run:?}"))?;
    let task = match (task_arg, info.data.tasks.as_slice()) {
        (Some(t), _) => t,
        (None, [one]) => Task::from_name(one)?,
        (None, []) => Task::TurnOffTheLight,
        (None, many) => bail!("run {run:?} was trained on tasks {many:?}: pick one with --task"),
    };
    *rig = rig_of_run(&info);
    let network_s = p.latency_ms.map(|_| cfg.latency.network_s);
    let policy = learned(run, &p.ensemble, &p.network, network_s, cfg)?;
    if policy.ensemble_size() > 1 {
        println!(
            "an ensemble of {} runs: {run:?} and {:?}; the mean of their chunks is executed",
            policy.ensemble_size(),
            p.ensemble
        );
    }
    let planned = plan_trials(task, a.episodes, a.seed);
    let run = run.to_path_buf();
    let policy = Box::new(policy);
    Ok((planned, Episodes::Learned { run, policy }))
}

/// The replays `spec` names (`replay:SESSION` repeated `--episodes` times, or `replay:all`
/// once each, of `--task` when given), each in its session's recorded scene.
fn replays_of(
    a: &SimArgs,
    spec: &str,
    task_arg: Option<Task>,
    shadow: Option<&Shadow>,
) -> anyhow::Result<(Vec<PlannedEpisode>, Episodes)> {
    let p = &a.policy;
    let Some(which) = spec.strip_prefix("replay:") else {
        bail!("--policy {spec:?}: expected replay:SESSION or replay:all");
    };
    let Some(root) = &p.catalog else {
        bail!("--policy replay:… needs --catalog");
    };
    let label_set = match (&p.labels, shadow) {
        // Beside a shadow, the labels it was trained on.
        (None, Some(shadow)) => shadow.label_set.clone(),
        _ => replay_label_set(p, root)?,
    };
    let sessions = if which == "all" {
        replay_sessions(root, None)?
            .into_iter()
            .filter(|s| task_arg.is_none_or(|t| t == s.task))
            .collect::<Vec<_>>()
    } else {
        let hits = replay_sessions(root, Some(which))?;
        match hits.len() {
            1 => hits,
            0 => bail!("replay:{which}: no accepted session with that id in {root:?}"),
            n => bail!("replay:{which}: {n} sessions start with it"),
        }
    };
    if sessions.is_empty() {
        let of_task = task_arg
            .map(|t| format!(" of task {t}"))
            .unwrap_or_default();
        bail!("replay:all: no accepted session{of_task} in {root:?}");
    }
    let repeat = if which == "all" { 1 } else { a.episodes };
    let planned = plan_replays(&sessions, task_arg, repeat, a.seed);
    let root = root.clone();
    Ok((planned, Episodes::Replay { root, label_set }))
}

/// One planned episode on the simulated robot, simulated or real time.
fn run_episode(
    a: &SimArgs,
    cfg: &RobotConfig,
    rig: &RigConfig,
    ep: &PlannedEpisode,
    episodes: &mut Episodes,
    shadow: Option<&mut Shadow>,
    observe: &mut dyn FnMut(&DeployEvent),
) -> anyhow::Result<EpisodeSummary> {
    let mut replay = match (&*episodes, &ep.replay) {
        (Episodes::Replay { root, label_set }, Some(id)) => {
            let labels = ReplayLabels::from_catalog(root, label_set, None, id)?;
            cfg.check_grid_period(labels.grid_period_s)
                .with_context(|| format!("replaying session {id}"))?;
            // With a recording, the cameras are rendered as for a learned policy.
            let replay = ReplayPolicy::of_labels(id, labels, cfg.latency.network_s);
            Some(replay.observing_images(a.rrd.is_some()))
        }
        _ => None,
    };
    let episodes_on = SimEpisodes {
        max_s: a.max_s,
        start_jitter_m: a.start_jitter_m,
        start_jitter_rad: a.start_jitter_deg.map(f64::to_radians),
    };
    let replay_s = replay.as_ref().map(|r| r.duration_s());
    if a.realtime {
        let (mut robot, max_s) = episodes_on.robot(ep, rig, cfg, replay_s)?;
        // The inference thread owns its source: a fresh one per episode.
        let mut source: Box<dyn ChunkSource> = match (replay, &*episodes) {
            (Some(r), _) => Box::new(r),
            (None, Episodes::Learned { run, policy }) => {
                let p = &a.policy;
                Box::new(learned(
                    run,
                    &p.ensemble,
                    &p.network,
                    policy.network_s(),
                    cfg,
                )?)
            }
            (None, Episodes::Replay { .. }) => bail!("nothing to deploy"),
        };
        source.reset(ep.seed);
        let s = mumi_deploy::run_realtime(&mut robot, source, cfg, max_s, estop(), observe)?;
        return Ok(s);
    }
    let source: &mut dyn ChunkSource = match (&mut replay, episodes) {
        (Some(r), _) => r,
        (None, Episodes::Learned { policy, .. }) => policy.as_mut(),
        (None, Episodes::Replay { .. }) => bail!("nothing to deploy"),
    };
    match shadow {
        Some(Shadow { policy, errors, .. }) => {
            let mut both = Shadowed::new(source, policy.as_mut(), errors)?;
            Ok(episodes_on.run_simulated(ep, rig, cfg, &mut both, replay_s, observe)?)
        }
        None => Ok(episodes_on.run_simulated(ep, rig, cfg, source, replay_s, observe)?),
    }
}

/// `--shadow`: the run asked beside the replays, the label set it was trained on, and its
/// errors so far.
struct Shadow {
    policy: Box<LearnedPolicy>,
    label_set: String,
    errors: PoseErrors,
}

/// `--shadow RUN`'s policy (the sampler as `network` says), and the rig it was trained at.
fn shadow_of(
    run: &Path,
    network: &NetworkArgs,
    cfg: &RobotConfig,
) -> anyhow::Result<(Shadow, RigConfig)> {
    let info = RunInfo::read(run).with_context(|| format!("reading run {run:?}"))?;
    let policy = Box::new(learned(run, &[], network, None, cfg)?);
    let shadow = Shadow {
        policy,
        label_set: info.data.label_set.clone(),
        errors: PoseErrors::default(),
    };
    Ok((shadow, rig_of_run(&info)))
}

/// The console line of the episodes together, and each failure mode's count.
fn print_aggregate(g: &Aggregate, tasks: &str, matching: Matching) {
    println!(
        "{} episodes of {tasks} with {} matching: success {:.0} % ({} of {}, 95 % CI {:.0}–{:.0} %), i* {:.2}, backward corrections {:.1} per episode, latency {:.0} ms",
        g.episodes,
        matching.name(),
        100.0 * g.success,
        g.successes,
        g.episodes,
        100.0 * g.success_ci95[0],
        100.0 * g.success_ci95[1],
        g.i_star_mean,
        g.backward_corrections,
        g.latency_ms.total.mean
    );
    for (mode, n) in &g.failure_modes {
        match g.miss_offsets.iter().find(|o| &o.mode == mode) {
            Some(o) => println!(
                "  failed at {mode}: {n}; the target at the closest approach: {}{}",
                o.describe(),
                o.describe_lag()
            ),
            None => println!("  failed at {mode}: {n}"),
        }
    }
    for p in &g.placements {
        println!("  {}: {}", p.goal, p.describe());
    }
    for r in g.regrasps.iter().filter(|r| r.missed > 0) {
        println!("  {}", r.describe());
    }
}

fn sim(a: SimArgs) -> anyhow::Result<()> {
    let matching = a.matching;
    let mut cfg = robot_config_with(a.robot_config.as_ref(), a.policy.latency_ms)?;
    cfg.matching = matching;
    if let Some(n) = a.executed {
        if n == 0 {
            bail!("--executed must be at least 1");
        }
        cfg.executed = n;
    }
    if a.start_jitter_m.is_some_and(|m| m < 0.0) || a.start_jitter_deg.is_some_and(|d| d < 0.0) {
        bail!("--start-jitter-m and --start-jitter-deg must not be negative");
    }
    let task_arg = a.task;
    let mut rig = RigConfig::default();
    let mut shadow = match &a.shadow {
        Some(run) => {
            let (shadow, shadow_rig) = shadow_of(run, &a.policy.network, &cfg)?;
            rig = shadow_rig;
            Some(shadow)
        }
        None => None,
    };
    let (planned, mut episodes) = match (&a.policy.run, &a.policy.policy) {
        (Some(run), _) => trials_of_run(&a, run, task_arg, &cfg, &mut rig)?,
        (None, Some(spec)) => replays_of(&a, spec, task_arg, shadow.as_ref())?,
        (None, None) => bail!("give --run RUN or --policy replay:SESSION"),
    };
    let rec = match &a.rrd {
        Some(p) => Some(mumi_viz::Recorder::to_file("mumi-deploy", p)?),
        None => None,
    };
    let mut trace = match &a.trace {
        Some(p) => Some(mumi_deploy::TraceWriter::create(p)?),
        None => None,
    };
    let bar = super::progress::bar("deploying", "episodes");
    bar.set_length(planned.len() as u64);
    let mut summaries = Vec::with_capacity(planned.len());
    let mut interrupted = None;
    let mut tick = 0i64;
    for (i, ep) in planned.iter().enumerate() {
        let mut logger = rec
            .as_ref()
            .map(|r| EpisodeRecorder::new(r, i, &cfg.mount, &mut tick));
        if let Some(t) = trace.as_mut() {
            t.episode(i);
        }
        let mut observe = |e: &DeployEvent| {
            if let Some(l) = logger.as_mut() {
                l.log(e);
            }
            if let Some(t) = trace.as_mut() {
                t.log(e);
            }
        };
        let s = run_episode(
            &a,
            &cfg,
            &rig,
            ep,
            &mut episodes,
            shadow.as_mut(),
            &mut observe,
        )?;
        if let Some(l) = logger.as_mut() {
            l.finish();
        }
        bar.inc(1);
        let what = match &ep.replay {
            Some(id) => format!("{}, replay of {id}, seed {}", ep.task, ep.seed),
            None => format!("{}, seed {}", ep.task, ep.seed),
        };
        bar.suspend(|| print_episode(i, &what, &s));
        summaries.push(s);
        if a.realtime && estop().load(Ordering::SeqCst) {
            interrupted = Some(Interrupted {
                episode: i,
                not_run: planned.len() - i - 1,
            });
            break;
        }
    }
    bar.finish_and_clear();
    if let Some(t) = trace {
        t.finish()?;
    }
    let report = Report {
        episodes: planned
            .iter()
            .zip(&summaries)
            .map(|(ep, s)| Episode {
                task: ep.task.name(),
                seed: ep.seed,
                session: ep.replay.clone(),
                matching: matching.name(),
                executed: cfg.executed,
                summary: s,
            })
            .collect(),
        aggregate: aggregate_of_finished(&summaries),
        shadow: shadow.as_ref().map(|s| s.errors.metrics()),
        interrupted,
    };
    let tasks: std::collections::BTreeSet<&str> = report.episodes.iter().map(|e| e.task).collect();
    let tasks = tasks.into_iter().collect::<Vec<_>>().join(", ");
    print_aggregate(&report.aggregate, &tasks, matching);
    if let (Some(m), Some(run)) = (&report.shadow, &a.shadow) {
        println!(
            "shadow {} beside the replays, against the replay's chunks:",
            run.display()
        );
        super::eval::print_offline(m);
    }
    write_summary(a.summary.as_ref(), &report)?;
    if let Some(r) = &rec {
        r.blueprint(&mumi_viz::deploy::deploy_blueprint(summaries.len()))?;
        r.flush()?;
    }
    match interrupted {
        Some(i) => Err(interrupted_error(i)),
        None => Ok(()),
    }
}

/// One real-time episode of a trained run on `robot`, the robot stopped after it.
fn run_on_robot(
    robot: &mut dyn Robot,
    a: &RobotArgs,
    cfg: &RobotConfig,
) -> anyhow::Result<EpisodeSummary> {
    let source = learned(&a.run, &a.ensemble, &a.network, None, cfg)?;
    let s = mumi_deploy::run_realtime(robot, Box::new(source), cfg, a.max_s, estop(), &mut |_| {})?;
    robot.emergency_stop()?;
    print_episode(0, a.task.name(), &s);
    Ok(s)
}

fn robot(a: RobotArgs) -> anyhow::Result<()> {
    let cfg = robot_config(a.robot_config.as_ref())?;
    let (task, s) = if !a.dry_run {
        let (Some(chest), Some(hand)) = (&a.chest_camera, &a.hand_camera) else {
            bail!("deploy robot needs --chest-camera and --hand-camera (or --dry-run)");
        };
        // Cameras first: nothing is enabled on the robot unless the policy can see.
        let cameras = mumi_deploy::Cameras::open(chest, hand, 90)?;
        let base = mumi_deploy::can::SocketCanBus::open(&a.base_can)?;
        let arm = mumi_deploy::can::SocketCanBus::open(&a.arm_can)?;
        let mut robot = mumi_deploy::AgileX::connect(Box::new(base), Box::new(arm), &cfg.mount)?
            .with_cameras(cameras);
        ("robot", run_on_robot(&mut robot, &a, &cfg)?)
    } else {
        let Some(path) = &a.candump else {
            bail!("--dry-run needs --candump FILE");
        };
        let log = mumi_deploy::can::CandumpBus::create(path)?;
        let base = mumi_deploy::can::CandumpBus::new(&a.base_can, log.clone(), path);
        let arm = mumi_deploy::can::CandumpBus::new(&a.arm_can, log, path);
        let task = a.task;
        let trial = SimEpisodes {
            max_s: a.max_s,
            start_jitter_m: None,
            start_jitter_rad: None,
        };
        let (sim, _) = trial.robot(
            &plan_trials(task, 1, 0)[0],
            &RigConfig::default(),
            &cfg,
            None,
        )?;
        let mut robot = DryRun::new(sim, Box::new(base), Box::new(arm), &cfg.mount)?;
        let s = run_on_robot(&mut robot, &a, &cfg)?;
        println!(
            "dry run: {} CAN frames written to {} ({} on base, {} on arm)",
            robot.frames_sent() + 1,
            path.display(),
            a.base_can,
            a.arm_can
        );
        (task.name(), s)
    };
    let report = Report {
        episodes: vec![Episode {
            task,
            seed: 0,
            session: None,
            matching: cfg.matching.name(),
            executed: cfg.executed,
            summary: &s,
        }],
        aggregate: aggregate_of_finished(std::slice::from_ref(&s)),
        shadow: None,
        interrupted: (s.outcome == "stopped").then_some(Interrupted {
            episode: 0,
            not_run: 0,
        }),
    };
    write_summary(a.summary.as_ref(), &report)?;
    match report.interrupted {
        Some(i) => Err(interrupted_error(i)),
        None => Ok(()),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.target {
        Target::Sim(a) => sim(a),
        Target::Robot(a) => robot(a),
    }
}
