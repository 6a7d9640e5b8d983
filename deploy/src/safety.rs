//! Safety between the executor and the actuators (paper §III-E): the lateral base command
//! clipped at 5 cm/s and low-passed (τ = 0.2 s), velocity and acceleration limits for the
//! base, speed limits for the hand target, arm targets kept inside the arm's reach, and a
//! watchdog.

use mumi_kinematics::{Isometry3, Translation3, interpolate};

use crate::config::{Limits, Mount};

/// A base command in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseCommand {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Lateral speed, m/s (a differential drive cannot follow it; it is filtered and
    /// reported, and the Tracer frame carries it as zero).
    pub lateral_mps: f64,
}

/// The filter's state between control ticks.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    limits: Limits,
    dt_s: f64,
    last: BaseCommand,
    last_hand: Option<Isometry3<f64>>,
    /// The hand target's last speed (m/s) and rotation rate (rad/s).
    hand_rates: (f64, f64),
}

impl SafetyFilter {
    /// A filter for control period `dt_s`.
    pub fn new(limits: &Limits, dt_s: f64) -> Self {
        Self {
            limits: limits.clone(),
            dt_s,
            last: BaseCommand::default(),
            last_hand: None,
            hand_rates: (0.0, 0.0),
        }
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Limits a raw base command: speeds clamped, accelerations bounded from the last
    /// command, the lateral component clipped and low-passed.
    pub fn base(&mut self, raw: BaseCommand) -> BaseCommand {
        let l = &self.limits;
        let dt = self.dt_s;
        let step = |last: f64, want: f64, max: f64, accel: f64| {
            let want = want.clamp(-max, max);
            last + (want - last).clamp(-accel * dt, accel * dt)
        };
        let v = step(self.last.v_mps, raw.v_mps, l.v_max_mps, l.accel_max_mps2);
        let w = step(
            self.last.omega_radps,
            raw.omega_radps,
            l.omega_max_radps,
            l.yaw_accel_max_radps2,
        );
        let lateral = raw
            .lateral_mps
            .clamp(-l.lateral_clip_mps, l.lateral_clip_mps);
        let k = 1.0 - (-dt / l.lateral_tau_s.max(1e-6)).exp();
        let lateral = self.last.lateral_mps + (lateral - self.last.lateral_mps) * k;
        self.last = BaseCommand {
            v_mps: v,
            omega_radps: w,
            lateral_mps: lateral,
        };
        self.last
    }

    /// The watchdog's command: zero at once (no ramp), remembered as the last command.
    pub fn stop(&mut self) -> BaseCommand {
        self.last = BaseCommand::default();
        self.last
    }

    /// Limits a chest-relative hand target: its motion from the last target bounded by the
    /// hand speed and rotation rate and by how much those may change in one period
    /// (acceleration limits), then pulled inside the arm's reach (from the arm base of
    /// `mount`).
    pub fn hand(&mut self, target: &Isometry3<f64>, mount: &Mount) -> Isometry3<f64> {
        let l = &self.limits;
        let dt = self.dt_s;
        let mut t = *target;
        if let Some(last) = self.last_hand {
            let dp = (t.translation.vector - last.translation.vector).norm();
            let dr = last.rotation.angle_to(&t.rotation);
            let (v_last, w_last) = self.hand_rates;
            let max_p = l
                .hand_speed_max_mps
                .min(v_last + l.hand_accel_max_mps2 * dt)
                * dt;
            let max_r = l
                .hand_rate_max_radps
                .min(w_last + l.hand_rot_accel_max_radps2 * dt)
                * dt;
            let fp = if dp > max_p { max_p / dp } else { 1.0 };
            let fr = if dr > max_r { max_r / dr } else { 1.0 };
            if fp.min(fr) < 1.0 {
                t = interpolate(&last, &t, fp.min(fr));
            }
            self.hand_rates = (
                (t.translation.vector - last.translation.vector).norm() / dt,
                last.rotation.angle_to(&t.rotation) / dt,
            );
        }
        let arm = mount.arm_target(&t);
        let p = arm.translation.vector;
        if p.norm() > l.reach_m {
            let inside =
                Isometry3::from_parts(Translation3::from(p * (l.reach_m / p.norm())), arm.rotation);
            t = mount.hand_of(&inside);
        }
        self.last_hand = Some(t);
        t
    }

    /// Holds the arm where it is: the next hand target's rate limit starts from `current`,
    /// at rest.
    pub fn hold_hand(&mut self, current: &Isometry3<f64>) {
        self.last_hand = Some(*current);
        self.hand_rates = (0.0, 0.0);
    }
}

/// Fires when it has not been fed for its timeout.
#[derive(Debug, Clone, Copy)]
pub struct Watchdog {
    timeout_s: f64,
    fed_at_s: f64,
}

impl Watchdog {
    /// A watchdog fed at `now_s`.
    pub fn new(timeout_s: f64, now_s: f64) -> Self {
        Self {
            timeout_s,
            fed_at_s: now_s,
        }
    }

    /// Feeds it.
    pub fn feed(&mut self, now_s: f64) {
        self.fed_at_s = now_s;
    }

    /// Whether it fired.
    pub fn expired(&self, now_s: f64) -> bool {
        now_s - self.fed_at_s > self.timeout_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::UnitQuaternion;

    #[test]
    fn lateral_is_clipped_and_low_passed() {
        let mut f = SafetyFilter::new(&Limits::default(), 0.1);
        let c = f.base(BaseCommand {
            lateral_mps: 0.3,
            ..Default::default()
        });
        // Clipped to 0.05, then one step of τ = 0.2 s at 0.1 s: 0.05 (1 − e^−0.5).
        assert!((c.lateral_mps - 0.05 * (1.0 - (-0.5f64).exp())).abs() < 1e-12);
        for _ in 0..50 {
            f.base(BaseCommand {
                lateral_mps: 0.3,
                ..Default::default()
            });
        }
        let c = f.base(BaseCommand {
            lateral_mps: 0.3,
            ..Default::default()
        });
        assert!((c.lateral_mps - 0.05).abs() < 1e-6);
    }

    #[test]
    fn speeds_and_accelerations_are_bounded() {
        let mut f = SafetyFilter::new(&Limits::default(), 0.1);
        let c = f.base(BaseCommand {
            v_mps: 5.0,
            omega_radps: -9.0,
            lateral_mps: 0.0,
        });
        // One step of 1 m/s² and 3 rad/s² at 0.1 s.
        assert!((c.v_mps - 0.1).abs() < 1e-12 && (c.omega_radps + 0.3).abs() < 1e-12);
        for _ in 0..100 {
            f.base(BaseCommand {
                v_mps: 5.0,
                omega_radps: -9.0,
                lateral_mps: 0.0,
            });
        }
        let c = f.base(BaseCommand::default());
        assert!((c.v_mps - 0.7).abs() < 1e-9, "{c:?}"); // from 0.8 down one step
        assert_eq!(f.stop(), BaseCommand::default());
    }

    #[test]
    fn hand_targets_are_rate_limited_and_kept_in_reach() {
        let mount = Mount::default();
        let mut f = SafetyFilter::new(&Limits::default(), 0.1);
        let here =
            Isometry3::from_parts(Translation3::new(0.0, 0.2, 0.4), UnitQuaternion::identity());
        f.hold_hand(&here);
        let far =
            Isometry3::from_parts(Translation3::new(0.0, 0.2, 0.6), UnitQuaternion::identity());
        // From rest the acceleration limit binds first: 3 m/s² for 0.1 s is 0.3 m/s, 3 cm.
        let t = f.hand(&far, &mount);
        assert!((t.translation.z - 0.43).abs() < 1e-9, "{t:?}");
        // Then 0.6 m/s (the speed limit): 6 cm more.
        let t = f.hand(&far, &mount);
        assert!((t.translation.z - 0.49).abs() < 1e-9, "{t:?}");
        // A target 2 m away is pulled to the reach sphere around the arm base.
        let mut f = SafetyFilter::new(&Limits::default(), 0.1);
        let out =
            Isometry3::from_parts(Translation3::new(0.0, 0.3, 2.1), UnitQuaternion::identity());
        let t = f.hand(&out, &mount);
        let arm = mount.arm_target(&t).translation.vector.norm();
        assert!((arm - 0.627).abs() < 1e-9, "{arm}");
    }

    #[test]
    fn watchdog_fires_after_its_timeout() {
        let mut w = Watchdog::new(0.2, 0.0);
        assert!(!w.expired(0.2));
        assert!(w.expired(0.21));
        w.feed(0.3);
        assert!(!w.expired(0.45));
    }
}
