//! The paper's four tasks (§V-A) as operator scripts in the simulated room: each starts and
//! ends with the hand camera shown to the board (the anchoring protocol), and moves the way
//! the data protocol asks: forward, backward, turning in place, little sideways.

use std::f64::consts::PI;

use mumi_kinematics::{Se2, wrap_angle};
use rand::Rng;

use crate::motion::{Event, HandTarget, Step};
use crate::scene::{Goal, SceneSpec, switch_key_m};
use crate::task::Task;
use crate::world::layout;
use crate::{Error, Result};

/// Where the hand is carried, in the body frame, m.
const CARRY_POS_M: [f64; 3] = [0.32, -0.18, -0.28];

/// The hand held in front of the body, camera pitched down: walking with it.
pub const CARRY: HandTarget = HandTarget::Body {
    pos_m: CARRY_POS_M,
    yaw_rad: 0.0,
    pitch_rad: 0.55,
};

/// The hand carried where [`CARRY`] holds it, its camera turned to look at `target_m` (`G`,
/// m): an object sighted on the way to it.
pub fn sight(target_m: [f64; 3]) -> HandTarget {
    HandTarget::LookAt {
        pos_m: CARRY_POS_M,
        target_m,
    }
}

/// The hand camera shown to the board from in front of the body.
pub fn show_board() -> HandTarget {
    let [cy, cz] = layout::BOARD_CENTRE_YZ;
    HandTarget::LookAt {
        pos_m: [0.35, -0.12, -0.1],
        target_m: [layout::BACK_WALL_X, cy, cz],
    }
}

/// A task's script in a scene: the operator's steps, and which of them are the task (the
/// others are the board gesture before and after, which anchoring needs but which is not a
/// training target).
#[derive(Debug, Clone)]
pub struct TaskScript {
    /// The task.
    pub task: Task,
    /// Where the operator starts.
    pub start: Se2,
    /// The steps, at nominal speed.
    pub steps: Vec<Step>,
    /// The task's steps: `steps[task_steps]`.
    pub task_steps: std::ops::Range<usize>,
}

impl TaskScript {
    /// Nominal length, s.
    pub fn nominal_duration_s(&self) -> f64 {
        self.steps.iter().map(|s| s.duration_s).sum()
    }

    /// When the task starts and ends at nominal speed, s from the script's start.
    pub fn task_span_s(&self) -> [f64; 2] {
        let until = |n: usize| self.steps[..n].iter().map(|s| s.duration_s).sum::<f64>();
        [until(self.task_steps.start), until(self.task_steps.end)]
    }
}

fn grip(point_m: [f64; 3], yaw_rad: f64, pitch_rad: f64) -> HandTarget {
    HandTarget::Grip {
        point_m,
        yaw_rad,
        pitch_rad,
    }
}

/// How a simulated operator moves beyond the script's marks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Operator {
    /// How far the operator's first approach above an object, or above the place it goes,
    /// lands from its mark (uniform on each horizontal axis of `G`, ± this), m; the descent
    /// after it corrects onto the object or the place. It puts into the demonstrations the
    /// correction a closed-loop policy needs when its reach ends off its mark (as a person's
    /// first reach does). Default 0: every approach lands on its mark.
    pub aim_imprecision_m: f64,
    /// The same for the approach above the place an object goes, when it differs from the
    /// approach above the object (`None`: [`Self::aim_imprecision_m`] for both), m. A
    /// closed-loop placement can end farther from its place than a grasp from its object
    /// (the carried object hides the place from the wrist camera), and the demonstrations
    /// then need corrections from that far. Default `None`.
    pub place_aim_imprecision_m: Option<f64>,
    /// How far the same approaches land above or below their marks (uniform on the vertical
    /// of `G`, ± this), m; the descent after it still ends on the object or the place, so
    /// the descents differ in length and a policy must see where the table is to end one
    /// (with every approach at one height, every descent is the same 10 cm and a policy can
    /// open the gripper on a clock). Default 0: every approach at its mark's height.
    pub aim_height_imprecision_m: f64,
    /// How far the operator's in-place turn from table A to table B ends from the heading
    /// they mean (uniform, ± this), rad; seeing table B off to one side, they then turn the
    /// rest in place before walking on. It puts into the demonstrations the correction a
    /// closed-loop policy needs when its turn ends short or long. Default 0: every turn ends
    /// on its heading.
    pub turn_imprecision_rad: f64,
    /// How much earlier than the end of the turn from table A to table B the operator's hand
    /// reaches the carry pose (the hand arrives at a uniform share of the turn in
    /// `[1 − this, 1]`, then holds still while the turn goes on), in `[0, 1)`. It takes out
    /// of the demonstrations a clock: with the hand arriving exactly as the turn ends, the
    /// hand's pose (in the state and in both cameras) says how much of the turn is left,
    /// whatever the base has turned. Default 0: the hand arrives as the turn ends.
    pub carry_timing_jitter: f64,
    /// How far the operator's walk from the turn to table B falls short of or beyond its
    /// 0.55 m (uniform, ± this), m, walked at their one pace (2 s for 0.55 m, so a longer
    /// walk takes longer); they place from where it ends. With [`Self::
    /// table_b_heading_imprecision_rad`] it spreads where they stand at table B as widely as
    /// a closed-loop walk ends, so that the demonstrations show the placement made from each
    /// of those stands (with a stand that barely varies, a policy can place at one fixed
    /// point of its body and still fit them). Default 0: every walk is 0.55 m.
    pub table_b_walk_imprecision_m: f64,
    /// How much of the turn to table B the operator leaves uncorrected (uniform, ± this),
    /// rad: the walk after it goes off by it and the placement is made from that heading;
    /// the walk back and the turn back undo it. Default 0: they face table B as meant.
    pub table_b_heading_imprecision_rad: f64,
    /// How far to the side of where they mean to the operator's stand at table B ends
    /// (uniform, ± this, left of the body positive), m: they walk there at the angle that
    /// takes them there, then turn in place to face table B as meant and place from that
    /// stand; the turn and walk back undo it. With [`Self::table_b_walk_imprecision_m`] it
    /// spreads the stand in both directions of the floor while the placing heading stays
    /// the demonstrations' own, so the data show placements from stands off the mark; the
    /// turn at table A then ends off table B's heading by the walk's angle, which the turn
    /// at the stand corrects. Default 0: they stand on the line they mean.
    pub table_b_side_imprecision_m: f64,
    /// The share of demonstrations whose first grasp slips, in `[0, 1]` (drawn per
    /// demonstration): the object falls out of the fingers as the hand starts to lift it,
    /// back onto the table, and the operator opens the gripper, goes down onto it again and
    /// grasps it. Every close is made on the object, so no demonstration teaches a close off
    /// it, and the close and the lift's start are those of a grasp that holds, so nothing
    /// before the drop says which it will be; the ones that slip show what to do with a
    /// closed, empty gripper above an object on the table, where a closed-loop policy's
    /// close that misses leaves it (a state no demonstration visits without them). Default
    /// 0: every grasp holds.
    pub regrasp_share: f64,
}

impl Operator {
    /// Where the operator's stand at table B ends: the walk's length along the heading they
    /// mean from its nominal `walk_m`, m, the heading left uncorrected, rad, and how far to
    /// the side (left positive) the stand lies, m (draws of the three table-B imprecisions
    /// from `rng`; no draw, so the rest of the stream is unchanged, without one).
    fn table_b_stand(&self, walk_m: f64, rng: &mut impl Rng) -> TableBStand {
        let along_m = walk_m + within(self.table_b_walk_imprecision_m, rng);
        let left_rad = within(self.table_b_heading_imprecision_rad, rng);
        TableBStand {
            along_m,
            left_rad,
            side_m: within(self.table_b_side_imprecision_m, rng),
        }
    }

    /// `mark_m` (G, m) as the operator's approach lands on it: moved by a draw of the aim
    /// imprecision and one of its height's from `rng` (no draw, so the rest of the stream is
    /// unchanged, without either).
    fn aim(&self, mark_m: [f64; 3], rng: &mut impl Rng) -> [f64; 3] {
        self.aim_within(self.aim_imprecision_m, mark_m, rng)
    }

    /// [`Self::aim`] for the approach above a place, with the place's own horizontal
    /// imprecision.
    fn aim_place(&self, mark_m: [f64; 3], rng: &mut impl Rng) -> [f64; 3] {
        let a = self
            .place_aim_imprecision_m
            .unwrap_or(self.aim_imprecision_m);
        self.aim_within(a, mark_m, rng)
    }

    fn aim_within(&self, a: f64, mark_m: [f64; 3], rng: &mut impl Rng) -> [f64; 3] {
        let [x, y, z] = mark_m;
        let (x, y) = (x + within(a, rng), y + within(a, rng));
        [x, y, z + within(self.aim_height_imprecision_m, rng)]
    }

    /// When the hand reaches the carry pose in the turn to table B, as a share of the turn:
    /// a draw of the carry timing jitter from `rng` (`None`, with no draw, without one).
    fn carry_by(&self, rng: &mut impl Rng) -> Option<f64> {
        let j = self.carry_timing_jitter.clamp(0.0, 0.999);
        (j > 0.0).then(|| rng.random_range(1.0 - j..=1.0))
    }

    /// The error of the operator's turn to table B, rad: a draw of the turn imprecision
    /// from `rng` (0, with no draw, without one).
    fn turn_error(&self, rng: &mut impl Rng) -> f64 {
        within(self.turn_imprecision_rad, rng)
    }

    /// Whether this demonstration's first grasp slips: a draw of the regrasp share from
    /// `rng` (`false`, with no draw, without one).
    fn slips(&self, rng: &mut impl Rng) -> bool {
        self.regrasp_share > 0.0 && rng.random_bool(self.regrasp_share.clamp(0.0, 1.0))
    }
}

/// Where an operator's stand at table B ends, from the heading they turned to at table A.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TableBStand {
    /// How far along the heading they mean, m.
    along_m: f64,
    /// The heading left uncorrected, rad (left positive): they place from it.
    left_rad: f64,
    /// How far to the side of that line, m (left positive): they walk off at an angle and
    /// turn back onto the heading before placing.
    side_m: f64,
}

impl TableBStand {
    /// The angle the walk goes off the placing heading by, rad (left positive).
    fn walk_off_rad(&self) -> f64 {
        self.side_m.atan2(self.along_m)
    }

    /// How far the walk goes, m.
    fn walk_m(&self) -> f64 {
        self.side_m.hypot(self.along_m)
    }
}

/// A uniform draw within ± `a` from `rng`; 0, with no draw, when `a` is not positive (so an
/// imprecision left at 0 leaves the rest of the stream unchanged).
fn within(a: f64, rng: &mut impl Rng) -> f64 {
    if a > 0.0 {
        rng.random_range(-a..=a)
    } else {
        0.0
    }
}

/// How far a person stands from where they mean to (uniform): position, m.
pub const STAND_IMPRECISION_M: f64 = 0.03;
/// See [`STAND_IMPRECISION_M`]: heading, rad.
pub const STAND_IMPRECISION_RAD: f64 = 4.0 * PI / 180.0;

/// How long the lift after a grasp takes, s.
const LIFT_S: f64 = 1.0;

/// How far along the lift after a grasp the object of a grasp that slips falls out, as a
/// share of the lift: the hand has carried it a few centimetres, as a grasp that held does.
const SLIP_AT_SHARE: f64 = 0.4;

/// The close on `name` with the grip point at `at_m` (G, m, the fingers around the object,
/// the hand at `yaw_rad` and pitched down by `pitch_rad`) to `aperture`, then the lift to
/// `lift_m` (G, m) with the hand pitched down by `lift_pitch_rad`. When `slipped`, the
/// object falls out [`SLIP_AT_SHARE`] of the way along the lift: the operator stops, opens
/// the gripper, goes down onto the object again, closes, and lifts it.
fn close_and_lift(
    name: &str,
    at_m: [f64; 3],
    [yaw_rad, pitch_rad]: [f64; 2],
    aperture: f64,
    (lift_m, lift_pitch_rad): ([f64; 3], f64),
    slipped: bool,
) -> Vec<Step> {
    let close = || {
        Step::wait(0.8)
            .with_gripper(aperture)
            .with_event(Event::Grasp(name.into()))
    };
    let lifted = Step::hand(LIFT_S, grip(lift_m, yaw_rad, lift_pitch_rad));
    if !slipped {
        return vec![close(), lifted];
    }
    let k = SLIP_AT_SHARE;
    let part = grip(
        std::array::from_fn(|i| at_m[i] + k * (lift_m[i] - at_m[i])),
        yaw_rad,
        pitch_rad + k * (lift_pitch_rad - pitch_rad),
    );
    vec![
        close(),
        Step::hand(k * LIFT_S, part).with_event(Event::Drop(name.into())),
        Step::wait(0.4),
        Step::wait(0.6).with_gripper(1.0),
        Step::hand(1.2, grip(at_m, yaw_rad, pitch_rad)),
        close(),
        lifted,
    ]
}

/// Walks from `from` to `to` as the data protocol asks (turn in place, walk forward, turn in
/// place), at a person's pace: ~0.35 m/s and ~0.5 rad/s on average.
pub fn walk_to(from: Se2, to: Se2) -> [Step; 3] {
    let (dx, dy) = (to.x_m - from.x_m, to.y_m - from.y_m);
    let dist = (dx * dx + dy * dy).sqrt();
    let heading = if dist > 1e-3 {
        dy.atan2(dx)
    } else {
        from.yaw_rad
    };
    let turn1 = wrap_angle(heading - from.yaw_rad);
    let turn2 = wrap_angle(to.yaw_rad - heading);
    let turn_s = |a: f64| (a.abs() / 0.5).max(0.8);
    [
        Step::turn(turn_s(turn1), turn1),
        Step::walk((dist / 0.35).max(1.0), dist),
        Step::turn(turn_s(turn2), turn2),
    ]
}

/// Where a person ends up standing when they head for `nominal`: a draw of the stand
/// imprecision.
fn stand_near(nominal: Se2, rng: &mut impl Rng) -> Se2 {
    let j = |rng: &mut dyn rand::RngCore, m: f64| rng.random_range(-m..=m);
    Se2::new(
        nominal.x_m + j(rng, STAND_IMPRECISION_M),
        nominal.y_m + j(rng, STAND_IMPRECISION_M),
        nominal.yaw_rad + j(rng, STAND_IMPRECISION_RAD),
    )
}

/// Reach the closed gripper to the wall switch key at `key` (G, m), press it and hold it
/// pressed for a moment, as a person does.
fn press_switch(key: [f64; 3]) -> [Step; 3] {
    [
        Step::hand(2.0, grip([key[0] - 0.08, key[1], key[2]], 0.15, 0.1)).with_gripper(0.0),
        Step::hand(1.0, grip([key[0] + 0.004, key[1], key[2]], 0.15, 0.1))
            .with_event(Event::Press("switch".into())),
        Step::wait(0.5),
    ]
}

/// The walk from the turn at table A to the stand at table B, as meant, m: 2 s at the
/// operator's pace.
const NOMINAL_WALK_M: f64 = 0.55;

/// Pick `name` up at `pick` (the hand pitched down by `pitch_rad`, closing to
/// `grasp_aperture`), turn right to table B, place it at `place`, and come back to face
/// table A. Starts at `stand`; returns the steps and where they end.
/// The approaches above the pick and the place land as `operator` aims them, the turn to
/// table B ends as they turn (draws from `rng`; an imprecise turn is followed by the
/// corrective turn in place, so the walk and the placement start from the same heading), the
/// stand at table B ends where they walk to (a stand off to the side is walked to at an angle
/// and followed by a turn onto the placing heading), and the hand reaches the carry pose in
/// that turn when their timing says. They walk at one pace, so a walk longer than meant
/// takes longer: how far it has gone is not in its speed.
#[allow(clippy::too_many_arguments)]
fn pick_and_place_on_table_b(
    name: &str,
    stand: Se2,
    pick: [f64; 3],
    place: [f64; 3],
    pitch_rad: f64,
    grasp_aperture: f64,
    operator: &Operator,
    rng: &mut impl Rng,
) -> (Vec<Step>, Se2) {
    let turn = -1.2;
    let at = |p: [f64; 3], dx: f64, dy: f64, dz: f64| [p[0] + dx, p[1] + dy, p[2] + dz];
    let above_pick = operator.aim(at(pick, -0.03, 0.0, 0.09), rng);
    let above_place = operator.aim_place(at(place, 0.0, 0.0, 0.11), rng);
    let turn_error = operator.turn_error(rng);
    let stand_b = operator.table_b_stand(NOMINAL_WALK_M, rng);
    let (walk, left, off) = (stand_b.walk_m(), stand_b.left_rad, stand_b.walk_off_rad());
    // The first turn at the same pace whatever it misses by; the rest at a person's 0.5 rad/s.
    let first = turn + turn_error + left + off;
    let first_turn = Step {
        hand_by: operator.carry_by(rng),
        ..Step::turn(2.5 * (first / turn).abs(), first).with_hand(CARRY)
    };
    let small_turn = |a: f64| Step::turn((a.abs() / 0.5).max(0.8), a);
    // The walk at the operator's pace: the nominal 0.55 m in 2 s, a longer one for longer.
    let walk_s = 2.0 * (walk / NOMINAL_WALK_M);
    let correction = (turn_error != 0.0).then(|| small_turn(-turn_error).with_hand(CARRY));
    // Off to the side: onto the placing heading at the stand, back onto the walk's after.
    let onto_heading = (off != 0.0).then(|| small_turn(-off).with_hand(CARRY));
    let onto_walk = (off != 0.0).then(|| small_turn(off));
    let at_pick = at(pick, 0.0, 0.0, 0.01);
    let mut steps = vec![
        Step::hand(2.0, grip(above_pick, 0.0, pitch_rad)),
        Step::hand(1.2, grip(at_pick, 0.0, pitch_rad)),
    ];
    steps.extend(close_and_lift(
        name,
        at_pick,
        [0.0, pitch_rad],
        grasp_aperture,
        (at(pick, -0.08, 0.0, 0.16), 0.8),
        operator.slips(rng),
    ));
    steps.push(first_turn);
    steps.extend(correction);
    steps.push(Step::walk(walk_s, walk));
    steps.extend(onto_heading);
    steps.extend([
        Step::hand(2.0, grip(above_place, turn, pitch_rad)),
        Step::hand(1.2, grip(at(place, 0.0, 0.0, 0.01), turn, pitch_rad)),
        Step::wait(0.8)
            .with_gripper(1.0)
            .with_event(Event::Release(name.into())),
        Step::hand(1.0, grip(at(place, -0.05, 0.1, 0.2), turn, 0.7)),
    ]);
    steps.extend(onto_walk);
    steps.extend([
        Step::walk(walk_s, -walk).with_hand(CARRY),
        Step::turn(
            2.5 * ((turn + left + off) / turn).abs(),
            -(turn + left + off),
        ),
    ]);
    let end = steps.iter().fold(stand, |pose, s| s.base_end(pose));
    (steps, end)
}

/// The operator's script in `scene`: the board gesture, the task from the scene's start
/// (with a person's imprecision where they stand and, as `operator` says, where they aim,
/// from `rng`), the board gesture again.
pub fn script(scene: &SceneSpec, operator: &Operator, rng: &mut impl Rng) -> Result<TaskScript> {
    let object = |name: &str| -> Result<[f64; 3]> {
        scene
            .placement(name)
            .map(|p| p.xyz_m)
            .ok_or_else(|| Error::Scene {
                reason: format!("{} has no {name}", scene.task),
            })
    };
    let place_target = |name: &str| -> Result<[f64; 3]> {
        scene
            .goals
            .iter()
            .find_map(|g| match g {
                Goal::Place { object, at_m, .. } if object == name => Some(*at_m),
                _ => None,
            })
            .ok_or_else(|| Error::Scene {
                reason: format!("{} has no place goal for {name}", scene.task),
            })
    };
    let start = scene.start;
    let mut steps = vec![
        Step::hand(2.5, show_board()).with_gripper(1.0),
        Step::hand(1.0, CARRY),
    ];
    let first = steps.len();
    let [ax, ay] = layout::STAND_A_XY;
    let stand_a = stand_near(Se2::new(ax, ay, 0.0), rng);
    let [sx, sy] = layout::STAND_SWITCH_XY;
    let stand_switch = stand_near(Se2::new(sx, sy, 0.0), rng);
    let key = switch_key_m();
    match scene.task {
        Task::TeaBagPlacement => {
            let bag = object("tea_bag")?;
            let cup = place_target("tea_bag")?;
            let turn = -0.45;
            // Walking to the table, the operator keeps the tea bag in the gripper camera's
            // view, as a UMI operator sights the object before reaching for it: the bag is
            // the size of a few pixels to the chest camera, and only this view resolves it.
            steps.extend(walk_to(start, stand_a).map(|s| s.with_hand(sight(bag))));
            let above_bag = operator.aim([bag[0] - 0.02, bag[1], bag[2] + 0.08], rng);
            let above_cup = operator.aim_place([cup[0], cup[1], cup[2] + 0.11], rng);
            let at_bag = [bag[0], bag[1], bag[2] + 0.005];
            steps.extend([
                Step::hand(2.0, grip(above_bag, 0.0, 0.9)),
                Step::hand(1.2, grip(at_bag, 0.0, 0.9)),
            ]);
            steps.extend(close_and_lift(
                "tea_bag",
                at_bag,
                [0.0, 0.9],
                0.2,
                ([bag[0] - 0.06, bag[1] - 0.05, bag[2] + 0.15], 0.8),
                operator.slips(rng),
            ));
            steps.extend([
                Step::turn(2.0, turn).with_hand(grip(above_cup, turn, 0.9)),
                Step::hand(1.0, grip([cup[0], cup[1], cup[2] + 0.02], turn, 0.9)),
                Step::wait(0.8)
                    .with_gripper(1.0)
                    .with_event(Event::Release("tea_bag".into())),
                Step::hand(
                    1.0,
                    grip([cup[0] - 0.08, cup[1] + 0.04, cup[2] + 0.2], turn, 0.7),
                ),
                Step::turn(2.0, -turn).with_hand(CARRY),
                Step::walk(2.0, -0.4),
            ]);
        }
        Task::TurnOffTheLight => {
            steps.extend(walk_to(start, stand_switch).map(|s| s.with_hand(CARRY)));
            steps.extend(press_switch(key));
            steps.extend([
                Step::hand(
                    1.0,
                    grip([key[0] - 0.12, key[1] - 0.03, key[2] - 0.05], 0.1, 0.3),
                ),
                Step::hand(1.0, CARRY).with_gripper(1.0),
                Step::walk(2.0, -0.4),
            ]);
        }
        Task::BookPlacement => {
            let book = object("book")?;
            let target = place_target("book")?;
            steps.extend(walk_to(start, stand_a).map(|s| s.with_hand(CARRY)));
            steps.extend(
                pick_and_place_on_table_b("book", stand_a, book, target, 1.0, 0.25, operator, rng)
                    .0,
            );
        }
        Task::HouseholdManipulation => {
            let cup = object("cup")?;
            let target = place_target("cup")?;
            steps.extend(walk_to(start, stand_a).map(|s| s.with_hand(CARRY)));
            let (pick_place, end) =
                pick_and_place_on_table_b("cup", stand_a, cup, target, 0.9, 0.4, operator, rng);
            steps.extend(pick_place);
            // Then over to the switch.
            steps.extend(walk_to(end, stand_switch));
            steps.extend(press_switch(key));
            steps.extend([
                Step::hand(1.0, CARRY).with_gripper(1.0),
                Step::walk(2.0, -0.4),
            ]);
        }
    }
    let task_steps = first..steps.len();
    steps.extend([Step::hand(2.0, show_board()), Step::wait(0.5)]);
    Ok(TaskScript {
        task: scene.task,
        start,
        steps,
        task_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn names_round_trip() {
        for t in Task::ALL {
            assert_eq!(Task::from_name(t.name()).unwrap(), t);
        }
        assert!(Task::from_name("fly").is_err());
    }

    #[test]
    fn scripts_last_a_human_while_and_mark_the_task() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for t in Task::ALL {
            let scene = SceneSpec::draw(t, 1, crate::StartJitter::PAPER, &mut rng);
            let s = script(&scene, &Operator::default(), &mut rng).unwrap();
            let d = s.nominal_duration_s();
            assert!((15.0..60.0).contains(&d), "{t}: {d} s");
            let [a, b] = s.task_span_s();
            // The board gesture before (3.5 s) and after (2.5 s) is not the task.
            assert!(
                (a - 3.5).abs() < 1e-9 && (d - b - 2.5).abs() < 1e-9,
                "{t}: {a} {b} {d}"
            );
        }
    }

    /// The script an operator follows in the scene of `task` drawn from `seed` (the scene and
    /// the operator's draws from one seeded stream, as `mumi simulate` makes them).
    fn script_for(task: Task, seed: u64, operator: &Operator) -> TaskScript {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let scene = SceneSpec::draw(task, seed, crate::StartJitter::PAPER, &mut rng);
        script(&scene, operator, &mut rng).unwrap()
    }

    /// The grip points of a script's hand steps, in order.
    fn grip_points(s: &TaskScript) -> Vec<[f64; 3]> {
        s.steps
            .iter()
            .filter_map(|st| match st.hand {
                Some(HandTarget::Grip { point_m, .. }) => Some(point_m),
                _ => None,
            })
            .collect()
    }

    /// The base pose after each of a script's steps, in order.
    fn bases_after(s: &TaskScript) -> Vec<Se2> {
        s.steps
            .iter()
            .scan(s.start, |pose, st| {
                *pose = st.base_end(*pose);
                Some(*pose)
            })
            .collect()
    }

    #[test]
    fn a_grasp_that_slips_drops_its_object_and_is_made_again_on_it() {
        for task in PLACING {
            let held = script_for(task, 3, &Operator::default());
            let slipped = script_for(
                task,
                3,
                &Operator {
                    regrasp_share: 1.0,
                    ..Operator::default()
                },
            );
            // Five steps more: part of the lift, a look, the opening, the descent, the close.
            assert_eq!(slipped.steps.len(), held.steps.len() + 5, "{task}");
            let events = |s: &TaskScript| -> Vec<(usize, Event)> {
                s.steps
                    .iter()
                    .enumerate()
                    .filter_map(|(i, st)| st.event.clone().map(|e| (i, e)))
                    .collect()
            };
            let h = events(&held)[0].0;
            assert!(
                matches!(held.steps[h].event, Some(Event::Grasp(_))),
                "{task}"
            );
            let name = match &held.steps[h].event {
                Some(Event::Grasp(n)) => n.clone(),
                _ => unreachable!(),
            };
            // Grasped, dropped along the lift, grasped again where it lay.
            let e = events(&slipped);
            assert_eq!(
                e[..3],
                [
                    (h, Event::Grasp(name.clone())),
                    (h + 1, Event::Drop(name.clone())),
                    (h + 5, Event::Grasp(name.clone())),
                ],
                "{task}"
            );
            // Until the drop, the slipping grasp is the one that holds.
            assert_eq!(slipped.steps[..=h], held.steps[..=h], "{task}");
            let point = |st: &Step| match st.hand {
                Some(HandTarget::Grip { point_m, .. }) => point_m,
                _ => panic!("{task}: not a grip step: {st:?}"),
            };
            let on = point(&held.steps[h - 1]);
            let lift = point(&held.steps[h + 1]);
            let drop = point(&slipped.steps[h + 1]);
            for k in 0..3 {
                let along = on[k] + SLIP_AT_SHARE * (lift[k] - on[k]);
                assert!((drop[k] - along).abs() < 1e-12, "{task}: {drop:?}");
            }
            assert_eq!(slipped.steps[h + 3].gripper, Some(1.0), "{task}: opens");
            assert_eq!(
                point(&slipped.steps[h + 4]),
                on,
                "{task}: down onto it again"
            );
            // From the second grasp on, the held script's.
            assert_eq!(slipped.steps[h + 5..], held.steps[h..], "{task}");
        }
    }

    /// Grip points on their marks, as aimed, and the indices where the two differ.
    type Moved = (Vec<[f64; 3]>, Vec<[f64; 3]>, Vec<usize>);

    /// Seed 5's grip points of `task` on their marks and as `operator` aims them, and the
    /// indices where the two differ.
    fn moved_grip_points(task: Task, operator: &Operator) -> Moved {
        let on_mark = grip_points(&script_for(task, 5, &Operator::default()));
        let aimed = grip_points(&script_for(task, 5, operator));
        assert_eq!(on_mark.len(), aimed.len(), "{task}");
        let moved = (0..on_mark.len())
            .filter(|&i| on_mark[i] != aimed[i])
            .collect();
        (on_mark, aimed, moved)
    }

    /// The tasks that pick an object up and place it.
    const PLACING: [Task; 3] = [
        Task::TeaBagPlacement,
        Task::BookPlacement,
        Task::HouseholdManipulation,
    ];

    #[test]
    fn an_imprecise_aim_moves_only_the_approaches_and_the_descents_correct_it() {
        for task in PLACING {
            let (on_mark, aimed, moved) = moved_grip_points(
                task,
                &Operator {
                    aim_imprecision_m: 0.04,
                    ..Operator::default()
                },
            );
            // The approach above the pick and the one above the place; never a descent.
            assert_eq!(moved.len(), 2, "{task}: {moved:?}");
            for &i in &moved {
                let [dx, dy, dz] = std::array::from_fn(|k| aimed[i][k] - on_mark[i][k]);
                assert!(dx.abs() <= 0.04 && dy.abs() <= 0.04 && dz == 0.0, "{task}");
                assert_eq!(aimed[i + 1], on_mark[i + 1], "{task}: the descent after it");
            }
        }
    }

    #[test]
    fn the_place_has_its_own_aim_imprecision() {
        for task in PLACING {
            // Only the place's: the approach above the object stays on its mark.
            let (on_mark, aimed, moved) = moved_grip_points(
                task,
                &Operator {
                    place_aim_imprecision_m: Some(0.08),
                    ..Operator::default()
                },
            );
            assert_eq!(moved.len(), 1, "{task}: {moved:?}");
            let i = moved[0];
            let [dx, dy, dz] = std::array::from_fn(|k| aimed[i][k] - on_mark[i][k]);
            assert!(dx.abs() <= 0.08 && dy.abs() <= 0.08 && dz == 0.0, "{task}");
            assert!(dx.abs().max(dy.abs()) > 0.0, "{task}");
            assert_eq!(aimed[i + 1], on_mark[i + 1], "{task}: the descent after it");
            // With both, the object's approach keeps the shared one and the place's own
            // stays within its own.
            let both = Operator {
                aim_imprecision_m: 0.02,
                place_aim_imprecision_m: Some(0.08),
                ..Operator::default()
            };
            let (_, aimed, moved) = moved_grip_points(task, &both);
            assert_eq!(moved.len(), 2, "{task}: {moved:?}");
            let off = |i: usize| {
                (0..2)
                    .map(|k| (aimed[i][k] - on_mark[i][k]).abs())
                    .fold(0.0, f64::max)
            };
            assert!(off(moved[0]) <= 0.02 && off(moved[1]) <= 0.08, "{task}");
            // `None` is the shared imprecision, draw for draw.
            let shared = Operator {
                aim_imprecision_m: 0.04,
                ..Operator::default()
            };
            let same = Operator {
                place_aim_imprecision_m: Some(0.04),
                ..shared
            };
            assert_eq!(
                grip_points(&script_for(task, 5, &shared)),
                grip_points(&script_for(task, 5, &same)),
                "{task}"
            );
        }
    }

    #[test]
    fn an_imprecise_approach_height_moves_only_the_approaches_vertically() {
        for task in PLACING {
            let (on_mark, aimed, moved) = moved_grip_points(
                task,
                &Operator {
                    aim_height_imprecision_m: 0.03,
                    ..Operator::default()
                },
            );
            assert_eq!(moved.len(), 2, "{task}: {moved:?}");
            for &i in &moved {
                let [dx, dy, dz] = std::array::from_fn(|k| aimed[i][k] - on_mark[i][k]);
                assert!(dx == 0.0 && dy == 0.0 && dz.abs() <= 0.03, "{task}");
                assert!(dz != 0.0, "{task}");
                assert_eq!(aimed[i + 1], on_mark[i + 1], "{task}: the descent after it");
            }
            // Both imprecisions together move the approaches on every axis, within each.
            let both = grip_points(&script_for(
                task,
                5,
                &Operator {
                    aim_imprecision_m: 0.04,
                    aim_height_imprecision_m: 0.03,
                    ..Operator::default()
                },
            ));
            for &i in &moved {
                let [dx, dy, dz] = std::array::from_fn(|k| both[i][k] - on_mark[i][k]);
                assert!(
                    dx.abs() <= 0.04 && dy.abs() <= 0.04 && dz.abs() <= 0.03,
                    "{task}"
                );
            }
        }
    }

    #[test]
    fn an_imprecise_turn_to_table_b_is_corrected_before_the_walk() {
        for task in [Task::BookPlacement, Task::HouseholdManipulation] {
            let draw = |operator: &Operator| script_for(task, 7, operator);
            let on_heading = draw(&Operator::default());
            let turned = draw(&Operator {
                turn_imprecision_rad: 0.2,
                ..Operator::default()
            });
            // One step more: the corrective turn, right after the first.
            assert_eq!(turned.steps.len(), on_heading.steps.len() + 1, "{task}");
            let i = on_heading
                .steps
                .iter()
                .position(|s| s.base_end(Se2::new(0.0, 0.0, 0.0)).yaw_rad < -1.0)
                .unwrap();
            let base_after = |s: &TaskScript, n: usize| bases_after(s)[n - 1];
            let missed =
                base_after(&turned, i + 1).yaw_rad - base_after(&on_heading, i + 1).yaw_rad;
            assert!(
                wrap_angle(missed).abs() > 1e-6 && wrap_angle(missed).abs() <= 0.2,
                "{task}: {missed}"
            );
            // After the correction both stand alike, and the rest of the script is the same.
            let (a, b) = (base_after(&on_heading, i + 1), base_after(&turned, i + 2));
            assert!(wrap_angle(a.yaw_rad - b.yaw_rad).abs() < 1e-9, "{task}");
            assert!((a.translation() - b.translation()).norm() < 1e-9, "{task}");
            assert_eq!(grip_points(&on_heading), grip_points(&turned), "{task}");
        }
    }

    #[test]
    fn a_stand_off_at_table_b_moves_the_placing_base_and_nothing_the_hand_aims_at() {
        for task in [Task::BookPlacement, Task::HouseholdManipulation] {
            let draw = |operator: &Operator| script_for(task, 13, operator);
            let nominal = draw(&Operator::default());
            let off = draw(&Operator {
                table_b_walk_imprecision_m: 0.08,
                table_b_heading_imprecision_rad: 0.14,
                ..Operator::default()
            });
            assert_eq!(off.steps.len(), nominal.steps.len(), "{task}");
            // The hand goes to the same points of the room: it places on the mark from
            // wherever the operator stands.
            assert_eq!(grip_points(&nominal), grip_points(&off), "{task}");
            let (a, b) = (bases_after(&nominal), bases_after(&off));
            // The walk to table B ends elsewhere, within the draws: 0.55 ± 0.08 m long,
            // headed within 0.14 rad of table B.
            let walk = (0..nominal.steps.len())
                .find(|&i| nominal.steps[i].walk_m > 0.5 && a[i].yaw_rad < -1.0)
                .unwrap();
            let (from_a, from_b) = (a[walk - 1], b[walk - 1]);
            let walked = (b[walk].translation() - from_b.translation()).norm();
            assert!((walked - 0.55).abs() <= 0.08 + 1e-9, "{task}: {walked}");
            // At the operator's one pace, there and back: a longer walk takes longer.
            let pace = |s: &TaskScript, i: usize| s.steps[i].walk_m / s.steps[i].duration_s;
            let back_walk = (walk..off.steps.len())
                .find(|&i| off.steps[i].walk_m < -0.4)
                .unwrap();
            for (p, expected) in [(pace(&off, walk), 0.275), (pace(&off, back_walk), -0.275)] {
                assert!((p - expected).abs() < 1e-9, "{task}: {p} m/s");
            }
            assert!((pace(&nominal, walk) - 0.275).abs() < 1e-9, "{task}");
            assert!((off.steps[walk].duration_s - 2.0).abs() > 1e-3, "{task}");
            let heading = wrap_angle(b[walk].yaw_rad - a[walk].yaw_rad);
            assert!(heading.abs() <= 0.14 + 1e-9, "{task}: {heading}");
            assert!(
                (b[walk].translation() - a[walk].translation()).norm() > 1e-3,
                "{task}: the stand did not move"
            );
            assert!((from_a.translation() - from_b.translation()).norm() < 1e-9);
            // The walk back and the turn back undo it: from then on the two agree.
            let back = walk + 6;
            for i in back..a.len() {
                assert!(
                    (a[i].translation() - b[i].translation()).norm() < 1e-9
                        && wrap_angle(a[i].yaw_rad - b[i].yaw_rad).abs() < 1e-9,
                    "{task}: step {i}"
                );
            }
        }
    }

    #[test]
    fn a_stand_off_to_the_side_at_table_b_places_from_the_heading_meant() {
        for task in [Task::BookPlacement, Task::HouseholdManipulation] {
            let draw = |operator: &Operator| script_for(task, 17, operator);
            let nominal = draw(&Operator::default());
            let aside = draw(&Operator {
                table_b_side_imprecision_m: 0.06,
                ..Operator::default()
            });
            // Two steps more: onto the placing heading at the stand, back onto the walk's.
            assert_eq!(aside.steps.len(), nominal.steps.len() + 2, "{task}");
            assert_eq!(grip_points(&nominal), grip_points(&aside), "{task}");
            let (a, b) = (bases_after(&nominal), bases_after(&aside));
            let release = |s: &TaskScript| {
                s.steps
                    .iter()
                    .position(|st| matches!(st.event, Some(Event::Release(_))))
                    .unwrap()
            };
            let (ra, rb) = (release(&nominal), release(&aside));
            assert_eq!(rb, ra + 1, "{task}");
            // The placing stand: the nominal heading, moved sideways within 6 cm and not along.
            let moved = a[ra].between(&b[rb]);
            assert!(wrap_angle(moved.yaw_rad).abs() < 1e-9, "{task}");
            let (along, side) = (moved.x_m, moved.y_m);
            assert!(along.abs() < 1e-9, "{task}: {along}");
            assert!(
                side.abs() > 1e-3 && side.abs() <= 0.06 + 1e-9,
                "{task}: {side}"
            );
            // The turn and walk back undo it: the scripts end alike.
            let (ea, eb) = (a[a.len() - 1], b[b.len() - 1]);
            assert!(
                (ea.translation() - eb.translation()).norm() < 1e-9,
                "{task}"
            );
            assert!(wrap_angle(ea.yaw_rad - eb.yaw_rad).abs() < 1e-9, "{task}");
        }
    }

    #[test]
    fn a_jittered_carry_timing_moves_only_when_the_hand_arrives_in_the_turn_to_table_b() {
        for task in [Task::BookPlacement, Task::HouseholdManipulation] {
            let draw = |operator: &Operator| script_for(task, 11, operator);
            let on_time = draw(&Operator::default());
            let jittered = draw(&Operator {
                carry_timing_jitter: 0.6,
                ..Operator::default()
            });
            assert_eq!(on_time.steps.len(), jittered.steps.len(), "{task}");
            assert!(on_time.steps.iter().all(|s| s.hand_by.is_none()), "{task}");
            let changed: Vec<usize> = (0..on_time.steps.len())
                .filter(|&i| on_time.steps[i] != jittered.steps[i])
                .collect();
            // One step: the turn to table B carrying the hand, due in [0.4, 1] of it;
            // everything else as it was.
            assert_eq!(changed.len(), 1, "{task}: {changed:?}");
            for &i in &changed {
                let (a, b) = (&on_time.steps[i], &jittered.steps[i]);
                assert!(a.turn_rad < -1.0 && a.hand == Some(CARRY), "{task}");
                let share = b.hand_by.unwrap();
                assert!((0.4..=1.0).contains(&share), "{task}: {share}");
                assert_eq!(
                    Step {
                        hand_by: None,
                        ..b.clone()
                    },
                    *a,
                    "{task}"
                );
            }
        }
    }

    #[test]
    fn walking_to_a_stand_ends_there() {
        let from = Se2::new(0.7, 0.02, 0.2);
        let to = Se2::new(2.0, 0.55, -0.05);
        let end = walk_to(from, to).iter().fold(from, |p, s| s.base_end(p));
        assert!((end.translation() - to.translation()).norm() < 1e-9);
        assert!(wrap_angle(end.yaw_rad - to.yaw_rad).abs() < 1e-9);
    }
}
