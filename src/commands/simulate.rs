use std::path::PathBuf;

use anyhow::bail;
use mumi_sim::{Fault, RigConfig, Task};

/// Write synthetic sessions: `DIR/<session>.mcap` as the real rig records them, with
/// `DIR/<session>.truth.csv` (100 Hz ground truth, chest clock) and `.truth.json` beside each.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder to write into (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Number of sessions.
    #[arg(long, default_value_t = 1)]
    sessions: usize,
    /// Run seed; each session derives its own from it. Same seed, same files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Task. Without it, sessions cycle through the four.
    #[arg(long, value_enum)]
    task: Option<Task>,
    /// Session length, s (the operator slows down or speeds up). Default: the task's own.
    #[arg(long)]
    seconds: Option<f64>,
    /// Image width, px.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Image height, px.
    #[arg(long, default_value_t = 400)]
    height: u32,
    /// The hand camera's horizontal field of view, degrees (pinhole, in 30..=150). Without
    /// it, the chest camera's (80°, `fx` 380 px at 640 px wide). A wider view, as UMI's
    /// wrist fisheye, shows what an object held in the gripper hides from a narrow one; a
    /// robot deployed on these demonstrations must see through the same lens (`deploy sim`
    /// renders the one the run's sessions were recorded with). A wider lens shows the board
    /// to the hand camera in fewer pixels: at 120° record at 640 × 400, where it anchors as
    /// well as the default (at 320 × 200 the hand pose is 2.5× worse; BENCHMARKS.md).
    #[arg(long)]
    hand_fov_deg: Option<f64>,
    /// Put a fault in every session.
    #[arg(long, value_enum)]
    fault: Option<Fault>,
    /// How far the operator's first approach above an object or a place lands from its
    /// mark (uniform on each horizontal axis, ± this), m; the descent after it corrects.
    /// 0 (the default): every approach lands on its mark.
    #[arg(long, default_value_t = 0.0)]
    aim_imprecision_m: f64,
    /// The same for the approach above the place an object goes, when it should differ
    /// from the approach above the object, m. Without it: --aim-imprecision-m for both.
    #[arg(long)]
    place_aim_imprecision_m: Option<f64>,
    /// How far the same approaches land above or below their marks (uniform, ± this), m;
    /// the descent after it still ends on the object or the place, so descents differ in
    /// length. 0 (the default): every approach at its mark's height.
    #[arg(long, default_value_t = 0.0)]
    aim_height_imprecision_m: f64,
    /// How far the operator's turn from table A to table B (book, household) ends from its
    /// heading (uniform, ± this), degrees; they then turn the rest in place before walking
    /// on. 0 (the default): every turn ends on its heading.
    #[arg(long, default_value_t = 0.0)]
    turn_imprecision_deg: f64,
    /// How much earlier than the end of the turn to table B (book, household) the hand
    /// reaches the carry pose: it arrives at a uniform share of the turn in [1 − this, 1],
    /// in 0..1. 0 (the default): the hand arrives as the turn ends.
    #[arg(long, default_value_t = 0.0)]
    carry_timing_jitter: f64,
    /// How far the operator's walk to table B (book, household) falls short of or beyond its
    /// 0.55 m (uniform, ± this), m, walked at their one pace (a longer walk takes longer);
    /// they place from where it ends. 0 (the default): every walk is 0.55 m in 2 s.
    #[arg(long, default_value_t = 0.0)]
    table_b_walk_imprecision_m: f64,
    /// How much of the turn to table B (book, household) the operator leaves uncorrected
    /// (uniform, ± this), degrees: the walk and the placement go from that heading. 0 (the
    /// default): they face table B as meant.
    #[arg(long, default_value_t = 0.0)]
    table_b_heading_imprecision_deg: f64,
    /// How far to the side the operator's stand at table B (book, household) ends (uniform,
    /// ± this), m: they walk there at an angle, then turn to face table B as meant and
    /// place from there. 0 (the default): they stand on the line they mean.
    #[arg(long, default_value_t = 0.0)]
    table_b_side_imprecision_m: f64,
    /// The share of demonstrations whose first grasp slips (tea bag, book, household), in
    /// 0..=1: the object drops back onto the table as the hand lifts it, and the operator
    /// opens the gripper and grasps it again. 0 (the default): every grasp holds.
    #[arg(long, default_value_t = 0.0)]
    regrasp_share: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.sessions == 0 {
        bail!("--sessions must be at least 1");
    }
    if args.width < 64 || args.height < 64 || args.width > 4096 || args.height > 4096 {
        bail!("--width and --height must lie in 64..=4096 px");
    }
    if let Some(s) = args.seconds
        && !(s.is_finite() && (2.0..=3600.0).contains(&s))
    {
        bail!("--seconds must lie in 2..=3600");
    }
    if let Some(fov) = args.hand_fov_deg
        && !(fov.is_finite() && (30.0..=150.0).contains(&fov))
    {
        bail!("--hand-fov-deg must lie in 30..=150");
    }
    let defaults = RigConfig::default();
    let cfg = RigConfig {
        width: args.width,
        height: args.height,
        hand_fx_at_640: args
            .hand_fov_deg
            .map_or(defaults.hand_fx_at_640, RigConfig::fx_at_640_for_fov_deg),
        ..defaults
    };
    if !(args.aim_imprecision_m.is_finite() && (0.0..=0.2).contains(&args.aim_imprecision_m)) {
        bail!("--aim-imprecision-m must lie in 0..=0.2");
    }
    if args
        .place_aim_imprecision_m
        .is_some_and(|a| !(a.is_finite() && (0.0..=0.2).contains(&a)))
    {
        bail!("--place-aim-imprecision-m must lie in 0..=0.2");
    }
    if !(args.aim_height_imprecision_m.is_finite()
        && (0.0..=0.05).contains(&args.aim_height_imprecision_m))
    {
        bail!("--aim-height-imprecision-m must lie in 0..=0.05");
    }
    if !(args.turn_imprecision_deg.is_finite() && (0.0..=45.0).contains(&args.turn_imprecision_deg))
    {
        bail!("--turn-imprecision-deg must lie in 0..=45");
    }
    if !(args.carry_timing_jitter.is_finite() && (0.0..1.0).contains(&args.carry_timing_jitter)) {
        bail!("--carry-timing-jitter must lie in 0..1");
    }
    if !(args.table_b_walk_imprecision_m.is_finite()
        && (0.0..=0.2).contains(&args.table_b_walk_imprecision_m))
    {
        bail!("--table-b-walk-imprecision-m must lie in 0..=0.2");
    }
    if !(args.table_b_heading_imprecision_deg.is_finite()
        && (0.0..=20.0).contains(&args.table_b_heading_imprecision_deg))
    {
        bail!("--table-b-heading-imprecision-deg must lie in 0..=20");
    }
    if !(args.table_b_side_imprecision_m.is_finite()
        && (0.0..=0.2).contains(&args.table_b_side_imprecision_m))
    {
        bail!("--table-b-side-imprecision-m must lie in 0..=0.2");
    }
    if !(args.regrasp_share.is_finite() && (0.0..=1.0).contains(&args.regrasp_share)) {
        bail!("--regrasp-share must lie in 0..=1");
    }
    let operator = mumi_sim::Operator {
        carry_timing_jitter: args.carry_timing_jitter,
        aim_imprecision_m: args.aim_imprecision_m,
        place_aim_imprecision_m: args.place_aim_imprecision_m,
        aim_height_imprecision_m: args.aim_height_imprecision_m,
        turn_imprecision_rad: args.turn_imprecision_deg.to_radians(),
        table_b_walk_imprecision_m: args.table_b_walk_imprecision_m,
        table_b_heading_imprecision_rad: args.table_b_heading_imprecision_deg.to_radians(),
        table_b_side_imprecision_m: args.table_b_side_imprecision_m,
        regrasp_share: args.regrasp_share,
    };
    let specs: Vec<_> = mumi_sim::plan(
        args.sessions,
        args.seed,
        args.task,
        args.seconds,
        args.fault,
    )
    .into_iter()
    .map(|spec| mumi_sim::SessionSpec { operator, ..spec })
    .collect();
    let bar = super::progress::bar("simulate", "frames");
    let started = std::time::Instant::now();
    let results = mumi_sim::simulate(&specs, &cfg, &args.out, &bar);
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    let mut failed = 0;
    let mut frames = 0;
    for (spec, result) in specs.iter().zip(results) {
        match result {
            Ok(out) => {
                frames += out.frames;
                println!(
                    "{}  {:>5.1} s  {:>5} frames  {:>6.1} MB  {}",
                    out.mcap.display(),
                    out.seconds,
                    out.frames,
                    out.bytes as f64 / 1e6,
                    spec.fault
                        .map(|f| format!("fault: {}", f.name()))
                        .unwrap_or_else(|| spec.task.name().to_owned()),
                );
            }
            Err(err) => {
                failed += 1;
                eprintln!(
                    "error: session {}: {:#}",
                    spec.name,
                    anyhow::Error::from(err)
                );
            }
        }
    }
    println!(
        "wrote {} session(s), {frames} frames in {elapsed:.1} s ({:.0} frames/s) to {}",
        specs.len() - failed,
        frames as f64 / elapsed.max(1e-9),
        args.out.display()
    );
    if failed > 0 {
        bail!("{failed} of {} sessions failed", specs.len());
    }
    Ok(())
}
