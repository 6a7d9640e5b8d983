use std::path::PathBuf;

use anyhow::bail;
use mumi_labeling::{Action, State};
use mumi_training::{
    LatencyReport, Observation, Policy, Precision, Preset, TorchReference, bench_predict,
    compare_pytorch, unit_stats,
};

use super::NetworkArgs;

/// Benchmarks on this machine.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Latency of the full `predict` (two JPEGs decoded and cropped, the shared encoder, 10
    /// DDIM steps), warm, p50 and p95; with bf16, the largest chunk difference from f32 on
    /// the same weights and noise.
    Policy(PolicyArgs),
    /// The paper's open-loop replay check (§V-B): a straight trajectory replayed without
    /// feedback on the simulated robot, each time with its own actuation errors; the
    /// end-effector landing scatter along (X) and across (Y) the path, RMS about the mean.
    OpenLoop(OpenLoopArgs),
    /// Ingest throughput: the same sources ingested by 1, 2, 4 … concurrent `mumi ingest
    /// --shard i/N` workers into a fresh catalog each (a folder or `s3://`), every session
    /// once between them (checked); sessions and frames per second, commits, retries and
    /// writer-lock waits. `make bench-ingest` runs it against a local folder and SeaweedFS.
    Ingest(super::bench_ingest::IngestBenchArgs),
}

#[derive(Debug, clap::Args)]
struct OpenLoopArgs {
    /// Replays.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Length of the trajectory, m.
    #[arg(long, default_value_t = 2.0)]
    distance_m: f64,
    /// Its duration, s.
    #[arg(long, default_value_t = 8.0)]
    duration_s: f64,
    /// Seed of the first replay.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn open_loop(a: OpenLoopArgs) -> anyhow::Result<()> {
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if a.trials == 0 || !positive(a.distance_m) || !positive(a.duration_s) {
        bail!("--trials, --distance-m and --duration-s must be positive");
    }
    let spec = mumi_deploy::OpenLoopSpec {
        trials: a.trials,
        distance_m: a.distance_m,
        duration_s: a.duration_s,
        seed: a.seed,
        ..Default::default()
    };
    let r = mumi_deploy::open_loop_scatter(
        &spec,
        &mumi_sim::RigConfig::default(),
        &mumi_sim::SimRobotConfig::default(),
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "{} open-loop replays of {:.1} m in {:.1} s: landing scatter X RMS {:.1} cm, Y RMS {:.1} cm \
             (paper's robot: X < 2 cm, Y ≈ 4 cm); mean offset from the error-free landing ({:+.1}, {:+.1}) cm",
            a.trials,
            a.distance_m,
            a.duration_s,
            100.0 * r.x_rms_m,
            100.0 * r.y_rms_m,
            100.0 * r.bias_m[0],
            100.0 * r.bias_m[1]
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
struct PolicyArgs {
    /// A trained run folder.
    #[arg(long, conflicts_with = "preset")]
    run: Option<PathBuf>,
    /// A preset's network with random weights (default: paper).
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Timed predictions.
    #[arg(long, default_value_t = 20)]
    iters: usize,
    #[command(flatten)]
    network: NetworkArgs,
    /// Project `[step ; condition]` whole in every FiLM (as training does) instead of the
    /// step parts cached at load and the condition's once per call.
    #[arg(long)]
    no_film_cache: bool,
    /// Also run the same network in PyTorch eager (f32) on the same weights, input and
    /// noise, in this run, and print the ratio and the chunks' difference (diffusion policy
    /// only; `make bench-policy` installs the PyTorch it needs).
    #[arg(long)]
    compare_pytorch: bool,
    /// The Python interpreter for --compare-pytorch.
    #[arg(long, default_value = "python3", requires = "compare_pytorch")]
    python: PathBuf,
    /// A folder holding the `torch` package for --compare-pytorch (put on PYTHONPATH);
    /// default: $MUMI_TORCH_PYTHONPATH, else the interpreter's own.
    #[arg(long, requires = "compare_pytorch")]
    torch_path: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// A chest and a hand JPEG of a simulated session one second in (the rig's default 640x400
/// cameras), what a robot's frames cost to decode.
fn test_frames() -> anyhow::Result<[Vec<u8>; 2]> {
    let cfg = mumi_sim::RigConfig::default();
    let spec = mumi_sim::plan(1, 0, None, None, None).remove(0);
    let (scene, _) = mumi_sim::scene(&spec, &cfg)?;
    let t = 1.0;
    let state = scene.motion.at(t);
    let mut out = [Vec::new(), Vec::new()];
    for (slot, (node, pose)) in out.iter_mut().zip([
        (mumi_session::Node::Chest, state.world_from_chest),
        (mumi_session::Node::Hand, state.world_from_hand),
    ]) {
        let img = scene.render(&cfg.intrinsics(node), &pose, t, &state)?;
        *slot = mumi_sim::render::encode_jpeg(&img, 90)?;
    }
    Ok(out)
}

/// The benchmark's line (and its bf16/mixed difference line), or its JSON.
fn print_report(report: &LatencyReport, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} [{:?}, {}{}, {} threads, {} parameters, 2 x {}²]: predict p50 {:.1} ms, p95 {:.1} ms over {} (preprocess {:.1}, encoder {:.1}, denoiser {:.1} ms)",
            report.network,
            report.precision,
            report.device,
            match report.native_bf16 {
                Some(true) => " (native bf16)",
                Some(false) => " (no native bf16: bf16 emulated)",
                None => "",
            },
            report.threads,
            report.parameters,
            report.image_px,
            report.p50_ms,
            report.p95_ms,
            report.iters,
            report.mean_preprocess_ms,
            report.mean_encoder_ms,
            report.mean_denoise_ms
        );
        if let Some(d) = report.max_abs_diff_vs_f32 {
            println!(
                "{:?} vs f32, same weights and noise: max |Δ| of the normalised chunk {d:.4}",
                report.precision
            );
        }
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let a = match args.what {
        What::Policy(a) => a,
        What::OpenLoop(a) => return open_loop(a),
        What::Ingest(a) => return super::bench_ingest::run(a),
    };
    let precision = a.network.precision;
    if a.iters == 0 {
        bail!("--iters must be at least 1");
    }
    let device = a.network.device.resolve()?;
    let (name, load): (String, Box<dyn Fn(Precision) -> anyhow::Result<Policy>>) =
        match (&a.run, a.preset) {
            (Some(run), _) => {
                let run = run.clone();
                (
                    run.display().to_string(),
                    Box::new(move |p| Ok(Policy::load(&run, device, p)?)),
                )
            }
            (None, preset) => {
                let p = preset.unwrap_or(Preset::Paper);
                let name = clap::ValueEnum::to_possible_value(&p)
                    .map_or_else(|| format!("{p:?}"), |v| v.get_name().to_owned());
                let cfg = p.config();
                (
                    format!("preset {name} (random weights)"),
                    Box::new(move |prec| Ok(Policy::untrained(&cfg, unit_stats(), device, prec))),
                )
            }
        };
    let reference = a.network.steps(load(Precision::F32)?)?;
    let mut policy = match a.network.budget_ms {
        Some(_) => a.network.fit(reference.converted(Precision::F32)?)?,
        None => reference.converted(precision)?,
    };
    policy.set_film_cache(!a.no_film_cache);
    policy.set_draws(usize::from(a.network.draws), a.network.consensus);
    let [chest, hand] = test_frames()?;
    let obs = Observation {
        chest_jpeg: &chest,
        hand_jpeg: &hand,
        state: State {
            base: mumi_kinematics::Se2::new(0.1, 0.0, 0.05),
            hand_p_m: nalgebra::Vector3::new(0.2, 0.3, 0.5),
            hand_q: nalgebra::UnitQuaternion::identity(),
            gripper: 0.8,
        },
        delta_state: Action::hold(0.8),
    };
    let report = bench_predict(name, &policy, &reference, &obs, a.iters)?;
    if !a.compare_pytorch {
        return print_report(&report, a.json);
    }
    let torch = TorchReference {
        python: a.python,
        pythonpath: a
            .torch_path
            .or_else(|| std::env::var_os("MUMI_TORCH_PYTHONPATH").map(PathBuf::from)),
    };
    let dir = std::env::temp_dir().join(format!("mumi-bench-torch-{}", std::process::id()));
    let compared = compare_pytorch(&policy, &reference, &torch, a.iters, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let c = compared?;
    if a.json {
        let both = serde_json::json!({ "predict": report, "pytorch": c });
        println!("{}", serde_json::to_string_pretty(&both)?);
        return Ok(());
    }
    print_report(&report, false)?;
    println!(
        "network only (encoder + {} DDIM steps, same weights, input and noise, {} threads, {} calls): \
         mumi {:?} p50 {:.1} ms, p95 {:.1} ms; PyTorch {} eager f32 p50 {:.1} ms, p95 {:.1} ms \
         (encoder {:.1}, denoiser {:.1} ms): mumi {:.2}x faster at p50",
        reference.config().policy.schedule.inference_steps,
        c.threads,
        c.iters,
        c.precision,
        c.mumi_p50_ms,
        c.mumi_p95_ms,
        c.torch_version,
        c.torch_p50_ms,
        c.torch_p95_ms,
        c.torch_encoder_ms,
        c.torch_denoise_ms,
        c.speedup_p50
    );
    println!(
        "chunk vs PyTorch: max |Δ| {:.2e} for mumi f32 (the same network), {:.4} for mumi {:?} (normalised range [-1, 1])",
        c.f32_max_abs_diff_vs_torch, c.max_abs_diff_vs_torch, c.precision
    );
    Ok(())
}
