use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use mumi_catalog::{At, Catalog};
use mumi_deploy::{
    Aggregate, ChunkSource, DeployEvent, DryRun, EpisodeRecorder, EpisodeSummary, LearnedPolicy,
    Matching, ReplayLabels, ReplayPolicy, Robot, RobotConfig, SimBackend, replay_sessions,
};
use mumi_labeling::Variant;
use mumi_sim::{RigConfig, SceneSpec, SimRobotConfig, Task};
use mumi_training::{DeviceChoice, Policy, Precision, RunInfo};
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
    /// `replay:SESSION`: a catalog session replayed in its own scene through its recorded
    /// states (SESSION: its id or a unique prefix); `replay:all`: every accepted session of
    /// the label set (of --task, when given), one episode each.
    #[arg(long)]
    policy: Option<String>,
    /// Catalog root (for replay).
    #[arg(long)]
    catalog: Option<PathBuf>,
    /// Label set to replay (default: the catalog's only one).
    #[arg(long)]
    labels: Option<String>,
    /// End-to-end latency Δ, ms, split as the paper's robot: 33 ms image input, 22 ms
    /// dispatch, the rest network (a learned policy's measured time otherwise).
    #[arg(long, allow_negative_numbers = true)]
    latency_ms: Option<f64>,
    /// Weights: f32, bf16 or mixed.
    #[arg(long, default_value = "f32")]
    precision: String,
    /// auto, cpu or cuda.
    #[arg(long, default_value = "auto")]
    device: String,
}

#[derive(Debug, clap::Args)]
struct SimArgs {
    #[command(flatten)]
    policy: PolicyArgs,
    /// Task (default: the replayed session's, or the run's when it was trained on one).
    #[arg(long)]
    task: Option<String>,
    /// Episodes, each a trial of its own seed: the scene drawn by the protocol (objects
    /// reset by hand, ±2 cm, ±5°), the start randomised (10 cm, ±15°). A replay of one
    /// session repeats it.
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Chunk splicing: state (eq. 6), time or none.
    #[arg(long, default_value = "state")]
    matching: String,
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
    /// Summary JSON: {"episodes": [...], "aggregate": {...}}.
    #[arg(long)]
    summary: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct RobotArgs {
    /// A trained run folder.
    #[arg(long)]
    run: PathBuf,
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
    #[arg(long, default_value = "turn_off_the_light")]
    task: String,
    /// Robot config TOML.
    #[arg(long)]
    robot_config: Option<PathBuf>,
    /// Stop after this long, s.
    #[arg(long, default_value_t = 120.0)]
    max_s: f64,
    /// Weights: f32, bf16 or mixed.
    #[arg(long, default_value = "f32")]
    precision: String,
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

/// The paper's split of the latency (§IV-D): image input and dispatch, ms.
const INPUT_MS: f64 = 33.0;
const DISPATCH_MS: f64 = 22.0;

#[derive(Serialize)]
struct Episode<'a> {
    task: &'a str,
    seed: u64,
    /// The replayed session, for a replay.
    #[serde(skip_serializing_if = "Option::is_none")]
    session: Option<String>,
    matching: &'a str,
    #[serde(flatten)]
    summary: &'a EpisodeSummary,
}

#[derive(Serialize)]
struct Report<'a> {
    episodes: Vec<Episode<'a>>,
    aggregate: Aggregate,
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

/// The network time of `--latency-ms`.
fn network_s(latency_ms: Option<f64>) -> anyhow::Result<Option<f64>> {
    match latency_ms {
        Some(ms) if !ms.is_finite() || ms < 0.0 => {
            bail!("--latency-ms {ms}: expected a latency of 0 ms or more")
        }
        Some(ms) => Ok(Some(((ms - INPUT_MS - DISPATCH_MS).max(0.0)) * 1e-3)),
        None => Ok(None),
    }
}

fn learned(
    run: &Path,
    a_precision: &str,
    device: &str,
    latency_ms: Option<f64>,
) -> anyhow::Result<LearnedPolicy> {
    let Some(precision) = Precision::from_name(a_precision) else {
        bail!("--precision {a_precision:?}: expected f32, bf16 or mixed");
    };
    let info = RunInfo::read(run).with_context(|| format!("reading run {run:?}"))?;
    let Some(variant) = Variant::from_name(&info.data.variant) else {
        bail!(
            "run {run:?} was trained on labels of variant {:?} (expected chest or global)",
            info.data.variant
        );
    };
    let device = device.parse::<DeviceChoice>()?.resolve()?;
    let policy =
        Policy::load(run, device, precision).with_context(|| format!("loading run {run:?}"))?;
    Ok(LearnedPolicy::new(policy, network_s(latency_ms)?, variant))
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

/// Where an episode runs: a trial of a task, or a recorded session's scene.
enum Setting {
    Trial(Task),
    Scene(Box<SceneSpec>),
}

/// One episode to run: its setting, seed, and (for a replay) its session.
struct Planned {
    setting: Setting,
    task: Task,
    seed: u64,
    replay: Option<(String, f64)>,
}

fn sim(a: SimArgs) -> anyhow::Result<()> {
    let Some(matching) = Matching::from_name(&a.matching) else {
        bail!("--matching {:?}: expected state, time or none", a.matching);
    };
    let mut cfg = robot_config(a.robot_config.as_ref())?;
    cfg.matching = matching;
    let p = &a.policy;
    let task_arg = match &a.task {
        Some(t) => Some(Task::from_name(t)?),
        None => None,
    };
    let mut rig = RigConfig::default();
    let mut learned_policy = None;
    let mut replay_labels: Option<(PathBuf, String, f64)> = None;
    let is_replay;
    let planned: Vec<Planned> = match (&p.run, &p.policy) {
        (Some(run), _) => {
            is_replay = false;
            let info = RunInfo::read(run).with_context(|| format!("reading run {run:?}"))?;
            let task = match (task_arg, info.data.tasks.as_slice()) {
                (Some(t), _) => t,
                (None, [one]) => Task::from_name(one)?,
                (None, []) => Task::TurnOffTheLight,
                (None, many) => {
                    bail!("run {run:?} was trained on tasks {many:?}: pick one with --task")
                }
            };
            if let Some([w, h]) = info.data.camera_px {
                rig.width = w;
                rig.height = h;
            }
            learned_policy = Some(learned(run, &p.precision, &p.device, p.latency_ms)?);
            (0..a.episodes)
                .map(|i| Planned {
                    setting: Setting::Trial(task),
                    task,
                    seed: a.seed + i as u64,
                    replay: None,
                })
                .collect()
        }
        (None, Some(spec)) => {
            is_replay = true;
            let Some(which) = spec.strip_prefix("replay:") else {
                bail!("--policy {spec:?}: expected replay:SESSION or replay:all");
            };
            let Some(root) = &p.catalog else {
                bail!("--policy replay:… needs --catalog");
            };
            let label_set = replay_label_set(p, root)?;
            let net = network_s(p.latency_ms)?.unwrap_or(0.087);
            replay_labels = Some((root.clone(), label_set, net));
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
                bail!(
                    "replay:all: no accepted session{} in {root:?}",
                    task_arg
                        .map(|t| format!(" of task {t}"))
                        .unwrap_or_default()
                );
            }
            let repeat = if which == "all" { 1 } else { a.episodes };
            let mut out = Vec::new();
            for (k, s) in sessions.iter().enumerate() {
                for r in 0..repeat {
                    let seed = a.seed + (k * repeat + r) as u64;
                    let setting = match &s.scene {
                        Some(scene) => Setting::Scene(Box::new(scene.clone())),
                        None => {
                            tracing::warn!(
                                "session {} records no scene: replayed in a trial of {}",
                                s.id,
                                s.task
                            );
                            Setting::Trial(s.task)
                        }
                    };
                    out.push(Planned {
                        setting,
                        task: task_arg.unwrap_or(s.task),
                        seed,
                        replay: Some((s.id.clone(), 0.0)),
                    });
                }
            }
            out
        }
        (None, None) => bail!("give --run RUN or --policy replay:SESSION"),
    };
    let (jitter_m, jitter_deg) = if is_replay { (0.0, 0.0) } else { (0.10, 15.0) };
    let start_jitter_m = a.start_jitter_m.unwrap_or(jitter_m);
    let start_jitter_deg = a.start_jitter_deg.unwrap_or(jitter_deg);
    if start_jitter_m < 0.0 || start_jitter_deg < 0.0 {
        bail!("--start-jitter-m and --start-jitter-deg must not be negative");
    }
    let rec = match &a.rrd {
        Some(p) => Some(mumi_viz::Recorder::to_file("mumi-deploy", p)?),
        None => None,
    };
    let bar = super::progress::bar("deploying", "episodes");
    bar.set_length(planned.len() as u64);
    let mut summaries = Vec::with_capacity(planned.len());
    let mut tick = 0i64;
    for (i, ep) in planned.iter().enumerate() {
        let replay = match (&replay_labels, &ep.replay) {
            (Some((root, set, net)), Some((id, _))) => {
                let labels = ReplayLabels::from_catalog(root, set, None, id)?;
                Some(ReplayPolicy::of_labels(
                    id,
                    labels,
                    mumi_labeling::DT_S,
                    *net,
                ))
            }
            _ => None,
        };
        let max_s = replay
            .as_ref()
            .map_or(a.max_s, |r| a.max_s.min(r.duration_s() + 3.0));
        let sim_cfg = SimRobotConfig {
            actuation_delay_s: DISPATCH_MS * 1e-3,
            time_limit_s: max_s,
            start_jitter_m,
            start_jitter_rad: start_jitter_deg.to_radians(),
            ..SimRobotConfig::default()
        };
        let mut robot = match &ep.setting {
            Setting::Trial(task) => {
                SimBackend::trial(*task, ep.seed, &rig, &sim_cfg, INPUT_MS * 1e-3)?
            }
            Setting::Scene(scene) => {
                SimBackend::in_scene(scene, ep.seed, &rig, &sim_cfg, INPUT_MS * 1e-3)?
            }
        };
        let mut logger = rec
            .as_ref()
            .map(|r| EpisodeRecorder::new(r, i, &cfg.mount, &mut tick));
        let mut observe = |e: &DeployEvent| {
            if let Some(l) = logger.as_mut() {
                l.log(e);
            }
        };
        let s = if a.realtime {
            // The inference thread owns its source: a fresh one per episode.
            let mut source: Box<dyn ChunkSource> = match (replay, &p.run) {
                (Some(r), _) => Box::new(r),
                (None, Some(run)) => Box::new(learned(run, &p.precision, &p.device, p.latency_ms)?),
                (None, None) => bail!("nothing to deploy"),
            };
            source.reset(ep.seed);
            mumi_deploy::run_realtime(&mut robot, source, &cfg, max_s, estop(), &mut observe)?
        } else {
            let mut replay = replay;
            let source: &mut dyn ChunkSource = match (&mut replay, &mut learned_policy) {
                (Some(r), _) => r,
                (None, Some(l)) => l,
                (None, None) => bail!("nothing to deploy"),
            };
            source.reset(ep.seed);
            mumi_deploy::run_simulated(&mut robot, source, &cfg, max_s, &mut observe)?
        };
        if let Some(l) = &logger {
            l.finish();
        }
        bar.inc(1);
        let what = match &ep.replay {
            Some((id, _)) => format!("{}, replay of {id}, seed {}", ep.task, ep.seed),
            None => format!("{}, seed {}", ep.task, ep.seed),
        };
        bar.suspend(|| print_episode(i, &what, &s));
        summaries.push((ep.task, ep.seed, ep.replay.as_ref().map(|r| r.0.clone()), s));
    }
    bar.finish_and_clear();
    let all: Vec<EpisodeSummary> = summaries.iter().map(|(_, _, _, s)| s.clone()).collect();
    let report = Report {
        episodes: summaries
            .iter()
            .map(|(task, seed, session, s)| Episode {
                task: task.name(),
                seed: *seed,
                session: session.clone(),
                matching: matching.name(),
                summary: s,
            })
            .collect(),
        aggregate: Aggregate::of(&all),
    };
    let g = &report.aggregate;
    let tasks: std::collections::BTreeSet<&str> = report.episodes.iter().map(|e| e.task).collect();
    println!(
        "{} episodes of {} with {} matching: success {:.0} % ({} of {}, 95 % CI {:.0}–{:.0} %), i* {:.2}, backward corrections {:.1} per episode, latency {:.0} ms",
        g.episodes,
        tasks.into_iter().collect::<Vec<_>>().join(", "),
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
        println!("  failed at {mode}: {n}");
    }
    write_summary(a.summary.as_ref(), &report)?;
    if let Some(r) = &rec {
        r.flush()?;
    }
    Ok(())
}

/// One real-time episode of a trained run on `robot`, the robot stopped after it.
fn run_on_robot(
    robot: &mut dyn Robot,
    a: &RobotArgs,
    cfg: &RobotConfig,
) -> anyhow::Result<EpisodeSummary> {
    let source = learned(&a.run, &a.precision, "auto", None)?;
    let s = mumi_deploy::run_realtime(robot, Box::new(source), cfg, a.max_s, estop(), &mut |_| {})?;
    robot.emergency_stop()?;
    print_episode(0, &a.task, &s);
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
        let task = Task::from_name(&a.task)?;
        let sim_cfg = SimRobotConfig {
            actuation_delay_s: DISPATCH_MS * 1e-3,
            time_limit_s: a.max_s,
            ..SimRobotConfig::default()
        };
        let sim = SimBackend::trial(task, 0, &RigConfig::default(), &sim_cfg, INPUT_MS * 1e-3)?;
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
            summary: &s,
        }],
        aggregate: Aggregate::of(std::slice::from_ref(&s)),
    };
    write_summary(a.summary.as_ref(), &report)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.target {
        Target::Sim(a) => sim(a),
        Target::Robot(a) => robot(a),
    }
}
