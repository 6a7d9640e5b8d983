//! Renders one chest and one hand frame of a simulated session to PNG files, to look at.
//! `cargo run -p mumi-sim --example frame -- TASK SEED T_S OUT_PREFIX`
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let task = mumi_sim::Task::from_name(
        args.get(1)
            .map(String::as_str)
            .unwrap_or("tea_bag_placement"),
    )?;
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let t: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1.0);
    let prefix = args.get(4).cloned().unwrap_or_else(|| "frame".into());
    let cfg = mumi_sim::RigConfig::default();
    let spec = mumi_sim::plan(1, seed, Some(task), None, None).remove(0);
    let (scene, _) = mumi_sim::scene(&spec, &cfg)?;
    let state = scene.motion.at(t);
    for (node, pose) in [
        (mumi_session::Node::Chest, state.world_from_chest),
        (mumi_session::Node::Hand, state.world_from_hand),
    ] {
        let img = scene.render(&cfg.intrinsics(node), &pose, t, &state)?;
        let path = format!("{prefix}-{node}.png");
        opencv::imgcodecs::imwrite_def(&path, &img)?;
        println!("{path}");
    }
    Ok(())
}
