//! Operator motion: a script of steps (walk, turn in place, move the hand, open or close the
//! gripper, grasp or release an object) compiled into smooth closed-form trajectories.
//!
//! Frames: `G` is the generator's world; the operator's *body* frame sits at the chest camera
//! centre on the base pose (x forward, y left, z up, no pitch); the chest camera looks forward
//! pitched down by [`ChestMount::pitch_rad`]. Every blend is minimum-jerk, so positions,
//! velocities and accelerations are continuous and the IMU sees a plausible signal.

use std::f64::consts::PI;

use mumi_kinematics::{Se2, interpolate};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The minimum-jerk blend `10τ³ − 15τ⁴ + 6τ⁵` on `[0, 1]`, clamped outside.
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// A camera orientation looking along a heading, pitched down, rolled: optical z along the
/// view direction, optical x to the right.
pub fn look(yaw_rad: f64, pitch_down_rad: f64, roll_rad: f64) -> UnitQuaternion<f64> {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_down_rad.sin_cos();
    let z = Vector3::new(cp * cy, cp * sy, -sp);
    let x = Vector3::new(sy, -cy, 0.0);
    let y = z.cross(&x);
    let level = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    level * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll_rad)
}

/// Where the chest camera sits on the operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChestMount {
    /// Camera height above the floor, m.
    pub height_m: f64,
    /// Downward pitch of the optical axis, rad.
    pub pitch_rad: f64,
}

impl ChestMount {
    /// `body ← chest camera`: the camera at the body frame's origin, pitched down.
    pub fn body_from_chest(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::identity(), look(0.0, self.pitch_rad, 0.0))
    }

    /// `chest camera ← hand camera` of a body-frame hand target ([`HandTarget::Body`]).
    pub fn chest_from_body_target(&self, target: HandTarget) -> Option<Isometry3<f64>> {
        match target {
            HandTarget::Body {
                pos_m,
                yaw_rad,
                pitch_rad,
            } => Some(
                self.body_from_chest().inverse()
                    * Isometry3::from_parts(
                        Translation3::from(Vector3::from(pos_m)),
                        look(yaw_rad, pitch_rad, 0.0),
                    ),
            ),
            _ => None,
        }
    }
}

impl Default for ChestMount {
    fn default() -> Self {
        Self {
            height_m: 1.35,
            pitch_rad: 15f64.to_radians(),
        }
    }
}

/// The gripper's fingertip point in the hand camera frame (between the fingertip markers), m.
pub const GRIP_POINT_IN_HAND: [f64; 3] = [0.0, 0.035, 0.11];

/// Where the hand should be at the end of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HandTarget {
    /// The hand camera pose in the body frame (x forward, y left, z up at the chest camera).
    Body {
        /// Position, m.
        pos_m: [f64; 3],
        /// View heading relative to the body, rad (left positive).
        yaw_rad: f64,
        /// Downward pitch, rad.
        pitch_rad: f64,
    },
    /// The fingertip point at a world point, the hand camera looking along a world heading
    /// pitched down.
    Grip {
        /// The fingertip point in `G`, m.
        point_m: [f64; 3],
        /// View heading in `G`, rad.
        yaw_rad: f64,
        /// Downward pitch, rad.
        pitch_rad: f64,
    },
    /// The hand camera looking at a world point from a body-frame position.
    LookAt {
        /// Hand camera position in the body frame, m.
        pos_m: [f64; 3],
        /// The point to look at, in `G`, m.
        target_m: [f64; 3],
    },
}

/// Something that happens to an object at the end of a step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// The object starts moving with the hand.
    Grasp(String),
    /// The object stays where it is.
    Release(String),
    /// The object falls out of the hand, back onto where it lay at the start (a grasp that
    /// slips as the hand lifts it).
    Drop(String),
    /// The fingertips press a switch.
    Press(String),
}

/// One step of a script: base and hand move together over `duration_s`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Step {
    /// Nominal duration, s.
    pub duration_s: f64,
    /// Distance walked along the heading (negative: backwards), m.
    pub walk_m: f64,
    /// Turn in place (with a walk: the arc's total turn), rad, left positive.
    pub turn_rad: f64,
    /// The hand's pose at the end of the step (or, with [`Step::hand_by`], earlier).
    pub hand: Option<HandTarget>,
    /// When the hand reaches [`Step::hand`], as a share of the step's duration in `(0, 1]`
    /// (it starts blending when the step starts and holds its target after); `None` (the
    /// default): at the step's end.
    pub hand_by: Option<f64>,
    /// The gripper aperture in `[0, 1]` at the end of the step.
    pub gripper: Option<f64>,
    /// What happens at the end of the step.
    pub event: Option<Event>,
}

impl Step {
    /// A step that only lasts.
    pub fn wait(duration_s: f64) -> Self {
        Self {
            duration_s,
            ..Default::default()
        }
    }
    /// Walks a distance.
    pub fn walk(duration_s: f64, walk_m: f64) -> Self {
        Self {
            duration_s,
            walk_m,
            ..Default::default()
        }
    }
    /// Turns in place.
    pub fn turn(duration_s: f64, turn_rad: f64) -> Self {
        Self {
            duration_s,
            turn_rad,
            ..Default::default()
        }
    }
    /// Moves the hand.
    pub fn hand(duration_s: f64, target: HandTarget) -> Self {
        Self {
            duration_s,
            hand: Some(target),
            ..Default::default()
        }
    }
    /// Also moves the hand.
    pub fn with_hand(mut self, target: HandTarget) -> Self {
        self.hand = Some(target);
        self
    }
    /// The hand reaches its target when this share of the step has passed, in `(0, 1]`
    /// ([`Motion::compile`] clamps it there), and holds it for the rest of the step.
    pub fn with_hand_by(mut self, share: f64) -> Self {
        self.hand_by = Some(share);
        self
    }
    /// Also sets the gripper.
    pub fn with_gripper(mut self, aperture: f64) -> Self {
        self.gripper = Some(aperture);
        self
    }
    /// Also fires an event at the end.
    pub fn with_event(mut self, event: Event) -> Self {
        self.event = Some(event);
        self
    }

    /// Where the base ends this step when it starts at `from`.
    pub fn base_end(&self, from: Se2) -> Se2 {
        BaseSegment {
            t0: 0.0,
            t1: 1.0,
            start: from,
            walk_m: self.walk_m,
            turn_rad: self.turn_rad,
        }
        .at(1.0)
    }
}

#[derive(Debug, Clone, Copy)]
struct BaseSegment {
    t0: f64,
    t1: f64,
    start: Se2,
    walk_m: f64,
    turn_rad: f64,
}

impl BaseSegment {
    fn at(&self, t: f64) -> Se2 {
        let s = min_jerk((t - self.t0) / (self.t1 - self.t0).max(1e-9));
        let dist = self.walk_m * s;
        let dtheta = self.turn_rad * s;
        let (dx, dy) = if self.turn_rad.abs() < 1e-9 || self.walk_m.abs() < 1e-9 {
            (dist, 0.0)
        } else {
            // A circular arc of curvature turn/walk.
            let kappa = self.turn_rad / self.walk_m;
            (dtheta.sin() / kappa, (1.0 - dtheta.cos()) / kappa)
        };
        self.start * Se2::new(dx, dy, dtheta)
    }
}

/// Hand keyframe: body_from_hand at a time.
#[derive(Debug, Clone, Copy)]
struct HandKey {
    t: f64,
    body_from_hand: Isometry3<f64>,
}

/// The operator's state at one instant, all in `G`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorState {
    /// The base (body frame) on the ground plane.
    pub base: Se2,
    /// `T^G_{C_c}`: chest camera optical frame, m.
    pub world_from_chest: Isometry3<f64>,
    /// `T^G_{C_h}`: hand camera optical frame, m.
    pub world_from_hand: Isometry3<f64>,
    /// Gripper aperture in `[0, 1]`.
    pub aperture: f64,
}

impl OperatorState {
    /// `T^{C_c}_{C_h}`: the chest-relative hand pose.
    pub fn chest_from_hand(&self) -> Isometry3<f64> {
        self.world_from_chest.inverse() * self.world_from_hand
    }
}

/// Small, smooth human imperfections: gait bob and sway, hand tremor. Amplitudes in m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gait {
    /// Step frequency, Hz.
    pub step_hz: f64,
    /// Vertical bob while walking at full speed, m.
    pub bob_m: f64,
    /// Lateral sway while walking, m (half the step frequency).
    pub sway_m: f64,
    /// Hand tremor amplitude, m.
    pub tremor_m: f64,
    /// Phase offsets, rad.
    pub phase_rad: [f64; 4],
}

impl Default for Gait {
    fn default() -> Self {
        Self {
            step_hz: 1.8,
            bob_m: 0.01,
            sway_m: 0.002,
            tremor_m: 0.0008,
            phase_rad: [0.0; 4],
        }
    }
}

/// A compiled script: closed-form base, chest, hand and gripper trajectories, and events.
#[derive(Debug, Clone)]
pub struct Motion {
    base: Vec<BaseSegment>,
    hand: Vec<HandKey>,
    gripper: Vec<(f64, f64)>,
    events: Vec<(f64, Event)>,
    duration_s: f64,
    chest: ChestMount,
    gait: Gait,
}

impl Motion {
    /// Compiles a script from a start pose. Step durations are multiplied by `time_scale`.
    pub fn compile(
        start: Se2,
        steps: &[Step],
        time_scale: f64,
        chest: ChestMount,
        gait: Gait,
        initial_hand: HandTarget,
        initial_gripper: f64,
    ) -> Self {
        let mut motion = Self {
            base: Vec::new(),
            hand: Vec::new(),
            gripper: vec![(0.0, initial_gripper)],
            events: Vec::new(),
            duration_s: 0.0,
            chest,
            gait,
        };
        let mut t = 0.0;
        let mut pose = start;
        let first = motion.resolve(initial_hand, pose);
        motion.hand.push(HandKey {
            t: 0.0,
            body_from_hand: first,
        });
        for step in steps {
            let t1 = t + step.duration_s * time_scale;
            let segment = BaseSegment {
                t0: t,
                t1,
                start: pose,
                walk_m: step.walk_m,
                turn_rad: step.turn_rad,
            };
            let end = segment.at(t1);
            motion.base.push(segment);
            if let Some(target) = step.hand {
                // The hand holds still until the step starts, then blends to its target.
                let hold = motion
                    .hand
                    .last()
                    .map(|k| k.body_from_hand)
                    .unwrap_or(first);
                if motion.hand.last().is_some_and(|k| k.t < t) {
                    motion.hand.push(HandKey {
                        t,
                        body_from_hand: hold,
                    });
                }
                let t_hand = step
                    .hand_by
                    .map_or(t1, |share| t + (t1 - t) * share.clamp(1e-3, 1.0));
                motion.hand.push(HandKey {
                    t: t_hand,
                    body_from_hand: motion.resolve(target, segment.at(t_hand)),
                });
            }
            if let Some(g) = step.gripper {
                let hold = motion
                    .gripper
                    .last()
                    .map(|k| k.1)
                    .unwrap_or(initial_gripper);
                if motion.gripper.last().is_some_and(|k| k.0 < t) {
                    motion.gripper.push((t, hold));
                }
                motion.gripper.push((t1, g.clamp(0.0, 1.0)));
            }
            if let Some(e) = &step.event {
                motion.events.push((t1, e.clone()));
            }
            pose = end;
            t = t1;
        }
        motion.duration_s = t;
        motion
    }

    /// Script length, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Events with their times, s.
    pub fn events(&self) -> &[(f64, Event)] {
        &self.events
    }

    /// `G ← body` at a base pose, without gait.
    fn world_from_body(&self, base: Se2) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(base.x_m, base.y_m, self.chest.height_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base.yaw_rad),
        )
    }

    /// `G ← chest camera` of a body standing still at `base` (no gait): where a robot's body
    /// camera at the chest mount looks from.
    pub fn chest_at(&self, base: Se2) -> Isometry3<f64> {
        self.world_from_body(base) * self.body_from_chest()
    }

    /// `body ← chest camera`.
    fn body_from_chest(&self) -> Isometry3<f64> {
        self.chest.body_from_chest()
    }

    fn resolve(&self, target: HandTarget, base: Se2) -> Isometry3<f64> {
        let body_from_world = self.world_from_body(base).inverse();
        match target {
            HandTarget::Body {
                pos_m,
                yaw_rad,
                pitch_rad,
            } => Isometry3::from_parts(
                Translation3::from(Vector3::from(pos_m)),
                look(yaw_rad, pitch_rad, 0.0),
            ),
            HandTarget::Grip {
                point_m,
                yaw_rad,
                pitch_rad,
            } => {
                let rot = look(yaw_rad, pitch_rad, 0.0);
                let grip = rot * Vector3::from(GRIP_POINT_IN_HAND);
                let world_from_hand =
                    Isometry3::from_parts(Translation3::from(Vector3::from(point_m) - grip), rot);
                body_from_world * world_from_hand
            }
            HandTarget::LookAt { pos_m, target_m } => {
                let world_from_body = self.world_from_body(base);
                let p = world_from_body * Point3::from(pos_m);
                let d = Point3::from(target_m) - p;
                let yaw = d.y.atan2(d.x);
                let pitch = (-d.z).atan2(d.xy().norm());
                let world_from_hand =
                    Isometry3::from_parts(Translation3::from(p.coords), look(yaw, pitch, 0.0));
                body_from_world * world_from_hand
            }
        }
    }

    /// The base pose at `t`, s (clamped to the script).
    pub fn base_at(&self, t: f64) -> Se2 {
        let i = self
            .base
            .partition_point(|s| s.t1 < t)
            .min(self.base.len().saturating_sub(1));
        match self.base.get(i) {
            Some(seg) => seg.at(t.max(seg.t0)),
            None => Se2::identity(),
        }
    }

    /// Walking speed envelope in `[0, 1]` at `t`.
    fn walking(&self, t: f64) -> f64 {
        let h = 1e-3;
        let a = self.base_at(t - h);
        let b = self.base_at(t + h);
        let v = (b.translation() - a.translation()).norm() / (2.0 * h);
        (v / 0.35).tanh()
    }

    /// The operator at `t`, s.
    pub fn at(&self, t: f64) -> OperatorState {
        let base = self.base_at(t);
        let g = &self.gait;
        let walking = self.walking(t);
        let phase = 2.0 * PI * g.step_hz * t;
        let bob = g.bob_m * walking * (phase + g.phase_rad[0]).sin();
        let sway = g.sway_m * walking * (0.5 * phase + g.phase_rad[1]).sin();
        let world_from_body = self.world_from_body(base) * Isometry3::translation(0.0, sway, bob);
        let world_from_chest = world_from_body * self.body_from_chest();

        let body_from_hand = self.hand_at(t);
        let tremor = Vector3::new(
            (2.0 * PI * 4.1 * t + g.phase_rad[2]).sin(),
            (2.0 * PI * 5.3 * t + g.phase_rad[3]).sin(),
            (2.0 * PI * 3.7 * t + g.phase_rad[2] + 1.0).sin(),
        ) * g.tremor_m;
        let world_from_hand = world_from_body
            * Isometry3::from_parts(Translation3::from(tremor), UnitQuaternion::identity())
            * body_from_hand;
        OperatorState {
            base,
            world_from_chest,
            world_from_hand,
            aperture: self.gripper_at(t),
        }
    }

    fn hand_at(&self, t: f64) -> Isometry3<f64> {
        let i = self.hand.partition_point(|k| k.t <= t);
        match (
            i.checked_sub(1).and_then(|j| self.hand.get(j)),
            self.hand.get(i),
        ) {
            (Some(a), Some(b)) => interpolate(
                &a.body_from_hand,
                &b.body_from_hand,
                min_jerk((t - a.t) / (b.t - a.t).max(1e-9)),
            ),
            (Some(a), None) => a.body_from_hand,
            (None, Some(b)) => b.body_from_hand,
            (None, None) => Isometry3::identity(),
        }
    }

    fn gripper_at(&self, t: f64) -> f64 {
        let i = self.gripper.partition_point(|k| k.0 <= t);
        match (
            i.checked_sub(1).and_then(|j| self.gripper.get(j)),
            self.gripper.get(i),
        ) {
            (Some(a), Some(b)) => a.1 + (b.1 - a.1) * min_jerk((t - a.0) / (b.0 - a.0).max(1e-9)),
            (Some(a), None) => a.1,
            (None, Some(b)) => b.1,
            (None, None) => 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn min_jerk_is_smooth_and_bounded() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert_relative_eq!(min_jerk(0.5), 0.5);
        assert_eq!(min_jerk(-1.0), 0.0);
        assert_eq!(min_jerk(2.0), 1.0);
    }

    #[test]
    fn look_points_the_optical_axis() {
        let q = look(PI / 2.0, 0.0, 0.0);
        assert_relative_eq!(q * Vector3::z(), Vector3::y(), epsilon = 1e-12);
        assert_relative_eq!(q * Vector3::x(), Vector3::x(), epsilon = 1e-12);
        let down = look(0.0, PI / 2.0, 0.0);
        assert_relative_eq!(down * Vector3::z(), -Vector3::z(), epsilon = 1e-12);
    }

    #[test]
    fn walk_and_turn_integrate_as_scripted() {
        let steps = [
            Step::walk(2.0, 1.0),
            Step::turn(1.0, PI / 2.0),
            Step::walk(1.0, 0.5),
            Step::walk(2.0, 1.0).with_hand(HandTarget::Body {
                pos_m: [0.3, 0.0, -0.2],
                yaw_rad: 0.0,
                pitch_rad: 0.3,
            }),
        ];
        let hand = HandTarget::Body {
            pos_m: [0.3, -0.1, -0.2],
            yaw_rad: 0.0,
            pitch_rad: 0.5,
        };
        let m = Motion::compile(
            Se2::identity(),
            &steps,
            1.0,
            ChestMount::default(),
            Gait::default(),
            hand,
            1.0,
        );
        assert_relative_eq!(m.duration_s(), 6.0);
        let b = m.base_at(2.0);
        assert_relative_eq!(b.x_m, 1.0, epsilon = 1e-12);
        let b = m.base_at(4.0);
        assert_relative_eq!(b.x_m, 1.0, epsilon = 1e-12);
        assert_relative_eq!(b.y_m, 0.5, epsilon = 1e-12);
        assert_relative_eq!(b.yaw_rad, PI / 2.0, epsilon = 1e-12);
        // The chest camera's SE(2) projection is the base pose (no lateral offset).
        let s = m.at(3.5);
        let proj = Se2::from_camera_pose(&s.world_from_chest);
        assert_relative_eq!(proj.yaw_rad, s.base.yaw_rad, epsilon = 1e-9);
        assert!((proj.translation() - s.base.translation()).norm() < 0.003);
    }

    #[test]
    fn a_hand_due_early_in_a_step_arrives_then_and_holds_while_the_base_goes_on() {
        let carry = HandTarget::Body {
            pos_m: [0.32, -0.18, -0.28],
            yaw_rad: 0.0,
            pitch_rad: 0.55,
        };
        let lifted = HandTarget::Body {
            pos_m: [0.4, 0.0, 0.0],
            yaw_rad: 0.0,
            pitch_rad: 0.8,
        };
        let compile = |step: Step| {
            Motion::compile(
                Se2::identity(),
                &[step, Step::wait(1.0)],
                1.0,
                ChestMount::default(),
                Gait::default(),
                lifted,
                1.0,
            )
        };
        let whole = compile(Step::turn(2.0, -1.2).with_hand(carry));
        let early = compile(Step::turn(2.0, -1.2).with_hand(carry).with_hand_by(0.4));
        let at_carry = whole.hand_at(2.0);
        // Due at 0.8 s: there then, and held to the end of the step and after.
        for t in [0.8, 1.3, 2.0, 2.5] {
            assert_relative_eq!(early.hand_at(t), at_carry, epsilon = 1e-12);
        }
        // Half-way to it at 0.4 s, while the whole-step blend is still near the start.
        let d = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
            (a.translation.vector - b.translation.vector).norm()
        };
        let start = whole.hand_at(0.0);
        let span = d(&start, &at_carry);
        assert_relative_eq!(d(&early.hand_at(0.4), &start), 0.5 * span, epsilon = 1e-9);
        assert!(d(&whole.hand_at(0.4), &start) < 0.2 * span);
        // The base turns the same in both.
        for t in [0.4, 0.8, 1.5, 2.0] {
            assert_eq!(early.base_at(t), whole.base_at(t));
        }
    }

    #[test]
    fn arc_ends_where_the_circle_says() {
        let seg = BaseSegment {
            t0: 0.0,
            t1: 1.0,
            start: Se2::identity(),
            walk_m: PI / 2.0,
            turn_rad: PI / 2.0,
        };
        let end = seg.at(1.0);
        assert_relative_eq!(end.x_m, 1.0, epsilon = 1e-12);
        assert_relative_eq!(end.y_m, 1.0, epsilon = 1e-12);
    }

    #[test]
    fn grip_target_puts_the_fingertips_on_the_point() {
        let steps = [Step::hand(
            1.0,
            HandTarget::Grip {
                point_m: [1.0, 0.2, 0.9],
                yaw_rad: 0.1,
                pitch_rad: 0.8,
            },
        )];
        let hand = HandTarget::Body {
            pos_m: [0.3, -0.1, -0.2],
            yaw_rad: 0.0,
            pitch_rad: 0.5,
        };
        let gait = Gait {
            tremor_m: 0.0,
            ..Gait::default()
        };
        let m = Motion::compile(
            Se2::identity(),
            &steps,
            1.0,
            ChestMount::default(),
            gait,
            hand,
            1.0,
        );
        let s = m.at(1.0);
        let grip = s.world_from_hand * Point3::from(GRIP_POINT_IN_HAND);
        assert_relative_eq!(grip, Point3::new(1.0, 0.2, 0.9), epsilon = 1e-9);
    }
}
