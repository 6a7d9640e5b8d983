//! Episodes on the simulated robot: a policy trained on global labels sees and commands the
//! hand in the start's level frame; the same seed gives the same episode twice.

use mumi_deploy::{
    ChunkSource, DeployEvent, Error, LearnedPolicy, Obs, RobotConfig, SimBackend, run_simulated,
};
use mumi_kinematics::Se2;
use mumi_labeling::{Action, Normalizer, Stats, Variant};
use mumi_sim::{RigConfig, SimRobotConfig, Task};
use mumi_training::{Policy, Precision, Preset};

fn still() -> SimRobotConfig {
    SimRobotConfig {
        start_jitter_m: 0.0,
        start_jitter_rad: 0.0,
        ..SimRobotConfig::default()
    }
}

/// Drives forward while holding the hand where it is in its frame; records what it saw.
struct Forward {
    variant: Variant,
    seen: Vec<Obs>,
}

impl ChunkSource for Forward {
    fn needs_images(&self) -> bool {
        false
    }
    fn variant(&self) -> Variant {
        self.variant
    }
    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        self.seen.push(obs.clone());
        let a = Action {
            base: Se2::new(0.015, 0.0, 0.0),
            ..Action::hold(1.0)
        };
        Ok((vec![a; 16], 0.087))
    }
}

/// The hand's position in the room and in the body camera frame over an episode.
fn drive(variant: Variant) -> (Forward, Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let rig = RigConfig::default();
    let mut robot = SimBackend::trial(Task::TurnOffTheLight, 1, &rig, &still(), 0.033).unwrap();
    let mut source = Forward {
        variant,
        seen: Vec::new(),
    };
    let (mut world, mut chest) = (Vec::new(), Vec::new());
    run_simulated(
        &mut robot,
        &mut source,
        &RobotConfig::default(),
        2.0,
        &mut |e| {
            if let DeployEvent::Tick { world: Some(w), .. } = e {
                let p = w.world_from_hand.translation.vector;
                world.push([p.x, p.y, p.z]);
                let c = (w.world_from_chest.inverse() * w.world_from_hand)
                    .translation
                    .vector;
                chest.push([c.x, c.y, c.z]);
            }
        },
    )
    .unwrap();
    (source, world, chest)
}

fn moved(path: &[[f64; 3]]) -> f64 {
    let (a, b) = (path[0], path[path.len() - 1]);
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
}

#[test]
fn a_global_label_policy_holds_the_hand_in_the_world_and_a_chest_one_on_the_body() {
    // Chest labels: the hand rides with the body (0.15 m/s for ~2 s, well inside the
    // arm's reach).
    let (chest_src, world, chest) = drive(Variant::Chest);
    assert!(moved(&world) > 0.15, "{}", moved(&world));
    assert!(moved(&chest) < 0.01, "{}", moved(&chest));
    // Global labels: the same chunks hold the hand in the start's level frame: it stays put
    // in the room while the base drives under it, and the policy's state says so. (It
    // creeps a few centimetres: each chunk holds the hand where it was measured, and the
    // arm trails its target.)
    let (global_src, world, chest) = drive(Variant::Global);
    assert!(moved(&world) < 0.05, "{}", moved(&world));
    assert!(moved(&chest) > 0.15, "{}", moved(&chest));
    let first = &global_src.seen[0].state;
    let last = &global_src.seen[global_src.seen.len() - 1].state;
    assert!(last.base.x_m > 0.15, "{:?}", last.base);
    assert!((last.hand_p_m - first.hand_p_m).norm() < 0.05);
    // The two frames differ by the body camera's pose: the chest state is the camera-frame
    // hand, the global one is not.
    let c0 = &chest_src.seen[0].state;
    assert!((c0.hand_p_m - first.hand_p_m).norm() > 0.05);
}

fn tiny_policy() -> LearnedPolicy {
    let n = Normalizer {
        min: vec![-1.0; 11],
        max: vec![1.0; 11],
        floor: Vec::new(),
    };
    let stats = Stats {
        state: n.clone(),
        delta_state: n.clone(),
        action: Normalizer {
            min: vec![-0.02; 11],
            max: vec![0.02; 11],
            floor: Vec::new(),
        },
    };
    tch::manual_seed(3);
    let policy = Policy::untrained(
        &Preset::Tiny.config(),
        stats,
        tch::Device::Cpu,
        Precision::F32,
    );
    LearnedPolicy::new(policy, Some(0.087), Variant::Chest)
}

/// The commands of a 4 s trial of seed `seed`.
fn commands(policy: &mut LearnedPolicy, seed: u64) -> Vec<[f64; 3]> {
    let rig = RigConfig {
        width: 160,
        height: 100,
        ..RigConfig::default()
    };
    let mut robot = SimBackend::trial(
        Task::TurnOffTheLight,
        seed,
        &rig,
        &SimRobotConfig::default(),
        0.033,
    )
    .unwrap();
    policy.reset(seed);
    let mut out = Vec::new();
    run_simulated(&mut robot, policy, &RobotConfig::default(), 4.0, &mut |e| {
        if let DeployEvent::Tick { command, .. } = e {
            let h = command.chest_from_hand.translation.vector;
            out.push([command.base.v_mps, command.base.omega_radps, h.x]);
        }
    })
    .unwrap();
    out
}

#[test]
fn the_same_seed_gives_the_same_episode_twice() {
    let mut p = tiny_policy();
    let a = commands(&mut p, 5);
    let b = commands(&mut p, 5);
    let c = commands(&mut p, 6);
    assert_eq!(a.len(), 40);
    assert_eq!(a, b);
    assert_ne!(a, c);
}

/// A summary records where the robot truly began: with the paper's start jitter, within
/// 10 cm and ±15° of the same scene's unjittered start, and elsewhere for another seed.
#[test]
fn a_summary_records_the_true_start() {
    let start = |seed: u64, cfg: &SimRobotConfig| -> [f64; 3] {
        let rig = RigConfig::default();
        let mut robot = SimBackend::trial(Task::TurnOffTheLight, seed, &rig, cfg, 0.033).unwrap();
        let mut source = Forward {
            variant: Variant::Chest,
            seen: Vec::new(),
        };
        let summary = run_simulated(
            &mut robot,
            &mut source,
            &RobotConfig::default(),
            0.3,
            &mut |_| {},
        )
        .unwrap();
        summary
            .start_base
            .expect("a simulated robot knows its start")
    };
    let jittered = SimRobotConfig::default();
    let nominal = start(1, &still());
    let drawn = start(1, &jittered);
    let moved_m = (drawn[0] - nominal[0]).hypot(drawn[1] - nominal[1]);
    let turned_deg = (drawn[2] - nominal[2]).to_degrees().abs();
    assert!(moved_m > 1e-4 && moved_m <= 0.10 + 1e-9, "{moved_m} m");
    assert!(
        turned_deg > 1e-3 && turned_deg <= 15.0 + 1e-9,
        "{turned_deg}°"
    );
    assert_ne!(drawn, start(2, &jittered));
}

/// Moves the hand 1 cm forward per step whatever it observes (a policy that follows the
/// task's phases rather than servoing); records the hand it was shown.
struct Reach {
    seen_x_m: Vec<f64>,
}

impl ChunkSource for Reach {
    fn needs_images(&self) -> bool {
        false
    }
    fn variant(&self) -> Variant {
        Variant::Chest
    }
    fn infer(&mut self, obs: &Obs) -> Result<(Vec<Action>, f64), Error> {
        self.seen_x_m.push(obs.state.hand_p_m.x);
        let a = Action {
            dp_m: mumi_kinematics::Vector3::new(0.01, 0.0, 0.0),
            ..Action::hold(1.0)
        };
        Ok((vec![a; 16], 0.087))
    }
}

/// How far the measured hand moved along the chest camera's x in 1.5 s of [`Reach`] on the
/// simulated arm (first-order lag, 0.15 s), at `T_a` 2 and Δ 142 ms; and the hand the policy
/// was last shown, relative to the first.
fn reach(anchor: mumi_deploy::HandAnchor) -> (f64, f64) {
    let rig = RigConfig::default();
    let mut robot = SimBackend::trial(Task::TurnOffTheLight, 1, &rig, &still(), 0.033).unwrap();
    let mut source = Reach {
        seen_x_m: Vec::new(),
    };
    let cfg = RobotConfig {
        executed: 2,
        hand_anchor: anchor,
        ..RobotConfig::default()
    };
    let mut hand_x = Vec::new();
    run_simulated(&mut robot, &mut source, &cfg, 1.5, &mut |e| {
        if let DeployEvent::Tick { world: Some(w), .. } = e {
            hand_x.push(
                (w.world_from_chest.inverse() * w.world_from_hand)
                    .translation
                    .x,
            );
        }
    })
    .unwrap();
    let seen = &source.seen_x_m;
    (
        hand_x[hand_x.len() - 1] - hand_x[0],
        seen[seen.len() - 1] - seen[0],
    )
}

/// Chunks rolled from the lagging measured hand restart it short at every splice: the
/// hand covers a fraction of the increments. From the target (observed and rolled from),
/// the hand moves as the increments say, and the policy is shown the target's progress.
#[test]
fn a_target_anchored_policy_moves_a_lagging_arm_by_its_increments() {
    use mumi_deploy::HandAnchor;
    let (measured, _) = reach(HandAnchor::Measured);
    let (target, seen) = reach(HandAnchor::Target);
    // 1 cm per 0.1 s from the first chunk's arrival (~0.14 s) on: ~13 cm of increments.
    assert!(target > 0.09, "target: {target}");
    assert!(
        measured < 0.7 * target,
        "measured {measured} vs target {target}"
    );
    assert!(
        seen > target,
        "shown {seen}, moved {target}: the target leads the arm"
    );
}
