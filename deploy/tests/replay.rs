//! The executor against the simulated robot with a replay policy (paper §IV-D): at 142 ms
//! latency and 0.3 m/s, state matching splices without backward corrections and with
//! `i*` where the latency puts it; executing from index 0 corrects backwards at most splices;
//! a stalled policy stops the base within the watchdog's 200 ms.

use mumi_deploy::{DeployEvent, Matching, ReplayPolicy, RobotConfig, SimBackend, run_simulated};
use mumi_kinematics::Se2;
use mumi_labeling::Action;
use mumi_sim::{RigConfig, SimRobotConfig, Task};

/// 20 s straight ahead at 0.3 m/s.
fn straight() -> Vec<Action> {
    vec![
        Action {
            base: Se2::new(0.03, 0.0, 0.0),
            ..Action::hold(1.0)
        };
        200
    ]
}

fn robot() -> SimBackend {
    // The paper's split of 142 ms: 33 ms input, 87 ms network, 22 ms dispatch.
    let cfg = SimRobotConfig {
        actuation_delay_s: 0.022,
        start_jitter_m: 0.0,
        start_jitter_rad: 0.0,
        ..SimRobotConfig::default()
    };
    SimBackend::trial(Task::TurnOffTheLight, 1, &RigConfig::default(), &cfg, 0.033).unwrap()
}

fn run(matching: Matching) -> mumi_deploy::EpisodeSummary {
    let cfg = RobotConfig {
        matching,
        ..RobotConfig::default()
    };
    let mut source = ReplayPolicy::new("straight", straight(), 0.1, 0.087);
    run_simulated(&mut robot(), &mut source, &cfg, 10.0, &mut |_| {}).unwrap()
}

#[test]
fn state_matching_splices_forward_and_none_corrects_backward() {
    let state = run(Matching::State);
    let none = run(Matching::None);
    let time = run(Matching::Time);
    for (name, s) in [("state", &state), ("time", &time), ("none", &none)] {
        eprintln!(
            "{name}: {} splices, i* {:.2} ± {:.2}, backward {}, latency {:.0} ms, tracking {:.4} m, max jerk {:.1}",
            s.splices,
            s.i_star_mean,
            s.i_star_std,
            s.backward_corrections,
            s.latency_ms.total.mean,
            s.tracking_rmse_m,
            s.max_jerk
        );
    }
    assert!(state.splices >= 10, "{}", state.splices);
    assert_eq!(state.backward_corrections, 0);
    // Δ = 142 ms is 1.42 periods; the chunk lands between ticks and is spliced at the next.
    let lat = state.latency_ms.total.mean;
    assert!((lat - 142.0).abs() < 1.0, "latency {lat}");
    assert!(
        state.i_star_mean >= lat / 100.0 - 0.5 && state.i_star_mean <= lat / 100.0 + 1.0,
        "i* {}",
        state.i_star_mean
    );
    // From index 0 the first waypoint is behind the robot at (nearly) every splice.
    assert!(
        none.backward_corrections * 10 >= none.splices * 8,
        "{} of {}",
        none.backward_corrections,
        none.splices
    );
    assert_eq!(none.i_star_mean, 0.0);
    // The chunks never ran dry under this latency: the only stopped ticks wait for the
    // first chunk (two periods at 142 ms).
    assert!(state.stop_ticks <= 2, "{}", state.stop_ticks);
}

#[test]
fn a_stalled_policy_stops_the_base_within_200_ms() {
    let cfg = RobotConfig::default();
    let mut source = ReplayPolicy::new("straight", straight(), 0.1, 0.087).stall_after(2.0);
    let mut last_moving = 0.0;
    let mut first_stop: Option<f64> = None;
    let mut commanded = Vec::new();
    let s = run_simulated(&mut robot(), &mut source, &cfg, 5.0, &mut |e| {
        if let DeployEvent::Tick { t_s, command, .. } = e {
            commanded.push((*t_s, command.base.v_mps));
            if command.target.is_some() {
                last_moving = *t_s;
            } else if first_stop.is_none() && *t_s > 1.0 {
                first_stop = Some(*t_s);
            }
        }
    })
    .unwrap();
    let stop = first_stop.expect("the base was stopped");
    // The last waypoint ran out at `last_moving`; the next tick commands zero.
    assert!(stop - last_moving <= 0.2 + 1e-9, "{last_moving} → {stop}");
    assert!(
        commanded
            .iter()
            .filter(|(t, _)| *t >= stop)
            .all(|(_, v)| *v == 0.0)
    );
    assert!(s.stop_ticks > 0);
}

#[test]
fn real_time_runs_on_deadlines_and_stops_on_the_emergency_stop() {
    use std::sync::atomic::{AtomicBool, Ordering};
    static STOP: AtomicBool = AtomicBool::new(false);
    let cfg = RobotConfig::default();
    let source = Box::new(ReplayPolicy::new("straight", straight(), 0.1, 0.087));
    let s = mumi_deploy::run_realtime(&mut robot(), source, &cfg, 1.0, &STOP, &mut |_| {}).unwrap();
    assert!(
        s.splices >= 2 && s.duration_s < 1.5 && s.stop_ticks <= 2,
        "{s:?}"
    );
    assert_eq!(s.backward_corrections, 0);
    let stopper = std::thread::spawn(|| {
        std::thread::sleep(std::time::Duration::from_millis(300));
        STOP.store(true, Ordering::SeqCst);
    });
    let source = Box::new(ReplayPolicy::new("straight", straight(), 0.1, 0.087));
    let s = mumi_deploy::run_realtime(&mut robot(), source, &cfg, 5.0, &STOP, &mut |_| {}).unwrap();
    stopper.join().unwrap();
    assert!(!s.success && s.duration_s < 0.6, "{}", s.duration_s);
}
