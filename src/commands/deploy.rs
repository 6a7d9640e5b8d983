use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use mumi_catalog::{At, Catalog};
use mumi_deploy::{
    Aggregate, ChunkSource, DeployEvent, DryRun, EpisodeSummary, LearnedPolicy, Matching,
    ReplayPolicy, Robot, RobotConfig, SimBackend,
};
use mumi_sim::{RigConfig, SimRobotConfig, Task};
use mumi_training::{DeviceChoice, Policy, Precision};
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
    /// `replay:SESSION`: a catalog session's own labelled chunks (SESSION: its id or a
    /// unique prefix).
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
    #[arg(long)]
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
    /// Task (default: the replayed session's, else turn_off_the_light).
    #[arg(long)]
    task: Option<String>,
    /// Episodes, each from its own randomised start (10 cm, ±15°).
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
    /// Start pose randomisation radius, m (§V-A: 0.10).
    #[arg(long, default_value_t = 0.10)]
    start_jitter_m: f64,
    /// Start heading randomisation, degrees (§V-A: 15).
    #[arg(long, default_value_t = 15.0)]
    start_jitter_deg: f64,
    /// Rerun recording: robot pose, chunks, i*, dropped waypoints, latency split, commands.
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

/// Makes each episode's chunk source.
type SourceFactory = Box<dyn FnMut() -> anyhow::Result<Box<dyn ChunkSource>>>;

/// The paper's split of the latency (§IV-D): image input and dispatch, ms.
const INPUT_MS: f64 = 33.0;
const DISPATCH_MS: f64 = 22.0;

#[derive(Serialize)]
struct Episode<'a> {
    task: &'a str,
    seed: u64,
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

/// A replay source, and the replayed session's task.
fn replay(a: &PolicyArgs, spec: &str, network_s: f64) -> anyhow::Result<(ReplayPolicy, Task)> {
    let Some(root) = &a.catalog else {
        bail!("--policy replay:SESSION needs --catalog");
    };
    let cat = Catalog::open_existing(root).with_context(|| format!("opening catalog {root:?}"))?;
    let label_set = match &a.labels {
        Some(l) => l.clone(),
        None => {
            let sets = cat.label_sets(&At::Latest)?;
            match sets.as_slice() {
                [one] => one.clone(),
                [] => bail!("catalog {root:?} has no label set: `mumi label` first"),
                many => bail!("catalog {root:?} has label sets {many:?}: pick one with --labels"),
            }
        }
    };
    let sessions = cat.sessions(&At::Latest)?;
    let ids: Vec<String> = sessions
        .column("session_id")?
        .str()?
        .iter()
        .map(|s| s.unwrap_or_default().to_owned())
        .collect();
    let tasks: Vec<String> = sessions
        .column("task")?
        .str()?
        .iter()
        .map(|s| s.unwrap_or_default().to_owned())
        .collect();
    let hits: Vec<usize> = (0..ids.len())
        .filter(|&i| ids[i].starts_with(spec))
        .collect();
    let i = match hits.as_slice() {
        [i] => *i,
        [] => bail!("replay:{spec}: no session with that id in {root:?}"),
        _ => bail!("replay:{spec}: {} sessions start with it", hits.len()),
    };
    let task = Task::from_name(&tasks[i])
        .with_context(|| format!("session {} has task {:?}", ids[i], tasks[i]))?;
    let source = ReplayPolicy::from_catalog(root, &label_set, None, &ids[i], network_s)?;
    Ok((source, task))
}

/// The network time of `--latency-ms`.
fn network_s(latency_ms: Option<f64>) -> Option<f64> {
    latency_ms.map(|ms| ((ms - INPUT_MS - DISPATCH_MS).max(0.0)) * 1e-3)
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
    let device = device.parse::<DeviceChoice>()?.resolve()?;
    let policy =
        Policy::load(run, device, precision).with_context(|| format!("loading run {run:?}"))?;
    Ok(LearnedPolicy::new(policy, network_s(latency_ms)))
}

/// Logs deploy events of episode `ep` to a recording.
struct Logger<'a> {
    rec: &'a mumi_viz::Recorder,
    ep: usize,
    tick: i64,
    images: bool,
}

impl Logger<'_> {
    fn log(&mut self, e: &DeployEvent) {
        let p = format!("deploy/episode{}", self.ep);
        let pt = |s: &mumi_labeling::State| [s.base.x_m as f32, s.base.y_m as f32, 0.0];
        match e {
            DeployEvent::Tick { state, command, .. } => {
                self.rec.set_sequence("tick", self.tick);
                self.tick += 1;
                let base = mumi_kinematics::Isometry3::from_parts(
                    mumi_kinematics::Translation3::new(state.base.x_m, state.base.y_m, 0.0),
                    mumi_kinematics::UnitQuaternion::from_euler_angles(
                        0.0,
                        0.0,
                        state.base.yaw_rad,
                    ),
                );
                let _ = self.rec.pose(&format!("{p}/robot/base"), &base);
                let _ = self
                    .rec
                    .scalar(&format!("{p}/command/v_mps"), command.base.v_mps);
                let _ = self.rec.scalar(
                    &format!("{p}/command/omega_radps"),
                    command.base.omega_radps,
                );
                let _ = self.rec.scalar(
                    &format!("{p}/command/lateral_mps"),
                    command.base.lateral_mps,
                );
                let _ = self
                    .rec
                    .scalar(&format!("{p}/command/gripper"), command.gripper);
                let _ = self.rec.scalar(
                    &format!("{p}/command/stopped"),
                    if command.is_stop() { 1.0 } else { 0.0 },
                );
            }
            DeployEvent::Splice { splice, rolled } => {
                let strip: Vec<[f32; 3]> = rolled.iter().map(pt).collect();
                let _ = self
                    .rec
                    .strip(&format!("{p}/chunk"), &strip, [230, 140, 40]);
                let kept: Vec<[f32; 3]> = rolled[splice.i_star..].iter().map(pt).collect();
                let _ = self
                    .rec
                    .strip(&format!("{p}/chunk_executed"), &kept, [60, 200, 90]);
                let _ = self
                    .rec
                    .scalar(&format!("{p}/splice/i_star"), splice.i_star as f64);
                let _ = self
                    .rec
                    .scalar(&format!("{p}/splice/dropped"), splice.dropped as f64);
                let _ = self.rec.scalar(
                    &format!("{p}/splice/backward"),
                    if splice.backward { 1.0 } else { 0.0 },
                );
                for (name, v) in [
                    ("input", splice.input_ms),
                    ("network", splice.network_ms),
                    ("dispatch", splice.dispatch_ms),
                    ("total", splice.total_ms()),
                ] {
                    let _ = self.rec.scalar(&format!("{p}/latency_ms/{name}"), v);
                }
            }
            DeployEvent::Images { jpegs, .. } if self.images => {
                let _ = self.rec.jpeg(&format!("{p}/camera/chest"), &jpegs[0]);
                let _ = self.rec.jpeg(&format!("{p}/camera/hand"), &jpegs[1]);
            }
            DeployEvent::Images { .. } => {}
        }
    }
}

fn print_episode(i: usize, s: &EpisodeSummary) {
    println!(
        "episode {i}: {} in {:.1} s; {} splices, i* {:.2} ± {:.2}, {} backward; latency {:.0} ms \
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
}

fn write_summary(path: Option<&PathBuf>, report: &Report) -> anyhow::Result<()> {
    if let Some(p) = path {
        std::fs::write(p, serde_json::to_string_pretty(report)?)
            .with_context(|| format!("writing {p:?}"))?;
    }
    Ok(())
}

fn sim(a: SimArgs) -> anyhow::Result<()> {
    let Some(matching) = Matching::from_name(&a.matching) else {
        bail!("--matching {:?}: expected state, time or none", a.matching);
    };
    let mut cfg = robot_config(a.robot_config.as_ref())?;
    cfg.matching = matching;
    let p = &a.policy;
    let mut replay_s = None;
    let (mut make, default_task): (SourceFactory, Task) = match (&p.run, &p.policy) {
        (Some(run), _) => {
            let run = run.clone();
            let (prec, dev, lat) = (p.precision.clone(), p.device.clone(), p.latency_ms);
            // One load, shared by the episodes: loading warms the policy up.
            let mut loaded = Some(learned(&run, &prec, &dev, lat)?);
            (
                Box::new(move || {
                    let l = match loaded.take() {
                        Some(l) => l,
                        None => learned(&run, &prec, &dev, lat)?,
                    };
                    Ok(Box::new(l) as Box<dyn ChunkSource>)
                }),
                Task::TurnOffTheLight,
            )
        }
        (None, Some(spec)) => {
            let Some(session) = spec.strip_prefix("replay:") else {
                bail!("--policy {spec:?}: expected replay:SESSION");
            };
            let net = network_s(p.latency_ms).unwrap_or(0.087);
            let (first, task) = replay(p, session, net)?;
            replay_s = Some(first.duration_s());
            let args_catalog = p.catalog.clone();
            let labels = p.labels.clone();
            let session = session.to_owned();
            (
                Box::new(move || {
                    let pa = PolicyArgs {
                        run: None,
                        policy: None,
                        catalog: args_catalog.clone(),
                        labels: labels.clone(),
                        latency_ms: None,
                        precision: "f32".into(),
                        device: "cpu".into(),
                    };
                    Ok(Box::new(replay(&pa, &session, net)?.0) as Box<dyn ChunkSource>)
                }),
                task,
            )
        }
        (None, None) => bail!("give --run RUN or --policy replay:SESSION"),
    };
    let task = match &a.task {
        Some(t) => Task::from_name(t)?,
        None => default_task,
    };
    let rec = match &a.rrd {
        Some(p) => Some(mumi_viz::Recorder::to_file("mumi-deploy", p)?),
        None => None,
    };
    let rig = RigConfig::default();
    let max_s = match replay_s {
        Some(d) => a.max_s.min(d + 3.0),
        None => a.max_s,
    };
    let sim_cfg = SimRobotConfig {
        actuation_delay_s: DISPATCH_MS * 1e-3,
        time_limit_s: max_s,
        start_jitter_m: a.start_jitter_m,
        start_jitter_rad: a.start_jitter_deg.to_radians(),
        ..SimRobotConfig::default()
    };
    let bar = super::progress::bar("deploying", "episodes");
    bar.set_length(a.episodes as u64);
    let mut summaries = Vec::with_capacity(a.episodes);
    for i in 0..a.episodes {
        let seed = a.seed + i as u64;
        let mut robot = SimBackend::new(task, seed, &rig, &sim_cfg, INPUT_MS * 1e-3)?;
        let mut source = make()?;
        let mut logger = rec.as_ref().map(|r| Logger {
            rec: r,
            ep: i,
            tick: 0,
            images: i == 0,
        });
        let mut observe = |e: &DeployEvent| {
            if let Some(l) = logger.as_mut() {
                l.log(e);
            }
        };
        let s = if a.realtime {
            mumi_deploy::run_realtime(&mut robot, source, &cfg, max_s, estop(), &mut observe)?
        } else {
            mumi_deploy::run_simulated(&mut robot, source.as_mut(), &cfg, max_s, &mut observe)?
        };
        bar.inc(1);
        print_episode(i, &s);
        summaries.push((seed, s));
    }
    bar.finish_and_clear();
    let all: Vec<EpisodeSummary> = summaries.iter().map(|(_, s)| s.clone()).collect();
    let report = Report {
        episodes: summaries
            .iter()
            .map(|(seed, s)| Episode {
                task: task.name(),
                seed: *seed,
                matching: matching.name(),
                summary: s,
            })
            .collect(),
        aggregate: Aggregate::of(&all),
    };
    let g = &report.aggregate;
    println!(
        "{} episodes of {} with {} matching: success {:.0} %, i* {:.2}, backward corrections {:.1} per episode, latency {:.0} ms",
        g.episodes,
        task,
        matching.name(),
        100.0 * g.success,
        g.i_star_mean,
        g.backward_corrections,
        g.latency_ms.total.mean
    );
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
    print_episode(0, &s);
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
        let sim = SimBackend::new(task, 0, &RigConfig::default(), &sim_cfg, INPUT_MS * 1e-3)?;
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
