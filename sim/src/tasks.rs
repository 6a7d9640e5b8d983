//! The paper's four tasks (§V-A) as operator scripts in the simulated room: each starts and
//! ends with the hand camera shown to the board (the anchoring protocol), and moves the way
//! the data protocol asks: forward, backward, turning in place, little sideways.

use std::f64::consts::FRAC_PI_2;

use mumi_kinematics::Se2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::motion::{Event, HandTarget, Step};
use crate::world::{self, Object, layout};
use crate::{Error, Result};

/// A task of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Navigate to table A, grasp a tea bag, place it into the cup.
    TeaBagPlacement,
    /// Navigate to the wall switch and press it.
    TurnOffTheLight,
    /// Pick a book up from table A and place it on table B.
    BookPlacement,
    /// Move the cup from table A to table B, then press the switch.
    HouseholdManipulation,
}

impl Task {
    /// All four, in the paper's order.
    pub const ALL: [Task; 4] = [
        Task::TeaBagPlacement,
        Task::TurnOffTheLight,
        Task::BookPlacement,
        Task::HouseholdManipulation,
    ];

    /// The name used on the command line and in the metadata record.
    pub fn name(self) -> &'static str {
        match self {
            Task::TeaBagPlacement => "tea_bag_placement",
            Task::TurnOffTheLight => "turn_off_the_light",
            Task::BookPlacement => "book_placement",
            Task::HouseholdManipulation => "household_manipulation",
        }
    }

    /// The task of a name.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == name)
            .ok_or_else(|| Error::UnknownTask { name: name.into() })
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The hand held in front of the body, camera pitched down: walking with it.
pub const CARRY: HandTarget = HandTarget::Body {
    pos_m: [0.32, -0.18, -0.28],
    yaw_rad: 0.0,
    pitch_rad: 0.55,
};

/// The hand camera shown to the board from in front of the body.
pub fn show_board() -> HandTarget {
    let [cy, cz] = layout::BOARD_CENTRE_YZ;
    HandTarget::LookAt {
        pos_m: [0.35, -0.12, -0.1],
        target_m: [layout::BACK_WALL_X, cy, cz],
    }
}

/// A task's objects (at jittered initial poses) and its script.
#[derive(Debug, Clone)]
pub struct TaskScript {
    /// The task.
    pub task: Task,
    /// Where the operator starts.
    pub start: Se2,
    /// Movable objects.
    pub objects: Vec<Object>,
    /// The steps, at nominal speed.
    pub steps: Vec<Step>,
}

impl TaskScript {
    /// Nominal length, s.
    pub fn nominal_duration_s(&self) -> f64 {
        self.steps.iter().map(|s| s.duration_s).sum()
    }
}

fn grip(point_m: [f64; 3], yaw_rad: f64, pitch_rad: f64) -> HandTarget {
    HandTarget::Grip {
        point_m,
        yaw_rad,
        pitch_rad,
    }
}

/// Reach the closed gripper to the wall switch at `switch` (G, m) and press it.
fn press_switch(switch: [f64; 3]) -> [Step; 2] {
    [
        Step::hand(
            2.0,
            grip([switch[0] - 0.08, switch[1], switch[2]], 0.15, 0.1),
        )
        .with_gripper(0.0),
        Step::hand(
            1.0,
            grip([switch[0] + 0.004, switch[1], switch[2]], 0.15, 0.1),
        )
        .with_event(Event::Press("switch")),
    ]
}

/// Walk `approach` metres to table A, pick `name` up at `pick` (the hand pitched down by
/// `pitch_rad`, closing to `grasp_aperture`), turn right to table B, place it at `place`,
/// and come back to face table A.
fn pick_and_place_on_table_b(
    name: &'static str,
    approach: f64,
    pick: [f64; 3],
    place: [f64; 3],
    pitch_rad: f64,
    grasp_aperture: f64,
) -> Vec<Step> {
    let turn = -1.2;
    let at = |p: [f64; 3], dx: f64, dy: f64, dz: f64| [p[0] + dx, p[1] + dy, p[2] + dz];
    vec![
        Step::walk(3.0, approach).with_hand(CARRY),
        Step::hand(2.0, grip(at(pick, -0.03, 0.0, 0.09), 0.0, pitch_rad)),
        Step::hand(1.2, grip(at(pick, 0.0, 0.0, 0.01), 0.0, pitch_rad)),
        Step::wait(0.8)
            .with_gripper(grasp_aperture)
            .with_event(Event::Grasp(name)),
        Step::hand(1.0, grip(at(pick, -0.08, 0.0, 0.16), 0.0, 0.8)),
        Step::turn(2.5, turn).with_hand(CARRY),
        Step::walk(2.0, 0.55),
        Step::hand(2.0, grip(at(place, 0.0, 0.0, 0.11), turn, pitch_rad)),
        Step::hand(1.2, grip(at(place, 0.0, 0.0, 0.01), turn, pitch_rad)),
        Step::wait(0.8)
            .with_gripper(1.0)
            .with_event(Event::Release(name)),
        Step::hand(1.0, grip(at(place, -0.05, 0.1, 0.2), turn, 0.7)),
        Step::walk(2.0, -0.55).with_hand(CARRY),
        Step::turn(2.5, -turn),
    ]
}

/// Builds a task's script; `rng` jitters object placement (±2 cm, ±5°) and the start pose
/// (±5 cm, ±3°) as human resets do.
pub fn script(task: Task, rng: &mut impl Rng) -> Result<TaskScript> {
    let j = |rng: &mut dyn rand::RngCore, m: f64| rng.random_range(-m..m);
    let start = Se2::new(
        layout::START_XY[0] + j(rng, 0.05),
        layout::START_XY[1] + j(rng, 0.05),
        j(rng, 3f64.to_radians()),
    );
    let top_a = layout::TABLE_A.2;
    let top_b = layout::TABLE_B.2;
    let mut steps = vec![
        Step::hand(2.5, show_board()).with_gripper(1.0),
        Step::hand(1.0, CARRY),
    ];
    // Walk from the start to a stand 0.32 m short of table A's front edge.
    let stand_x = layout::TABLE_A.0[0] - 0.32;
    let approach = stand_x - start.x_m;
    let objects;
    match task {
        Task::TeaBagPlacement => {
            let bag = [2.15 + j(rng, 0.02), 0.05 + j(rng, 0.02), top_a + 0.01];
            let cup = [2.16 + j(rng, 0.02), -0.32 + j(rng, 0.02), top_a + 0.05];
            objects = vec![
                world::object(
                    "tea_bag",
                    bag,
                    j(rng, 0.09),
                    [0.06, 0.05, 0.02],
                    [40, 170, 230],
                )?,
                world::object("cup", cup, j(rng, 0.09), [0.08, 0.08, 0.10], [200, 120, 40])?,
            ];
            let turn = -0.45;
            steps.extend([
                Step::walk(3.0, approach).with_hand(CARRY),
                Step::hand(2.0, grip([bag[0] - 0.02, bag[1], bag[2] + 0.08], 0.0, 0.9)),
                Step::hand(1.2, grip([bag[0], bag[1], bag[2] + 0.005], 0.0, 0.9)),
                Step::wait(0.8)
                    .with_gripper(0.2)
                    .with_event(Event::Grasp("tea_bag")),
                Step::hand(
                    1.0,
                    grip([bag[0] - 0.06, bag[1] - 0.05, bag[2] + 0.15], 0.0, 0.8),
                ),
                Step::turn(2.0, turn).with_hand(grip([cup[0], cup[1], cup[2] + 0.16], turn, 0.9)),
                Step::hand(1.0, grip([cup[0], cup[1], cup[2] + 0.07], turn, 0.9)),
                Step::wait(0.8)
                    .with_gripper(1.0)
                    .with_event(Event::Release("tea_bag")),
                Step::hand(
                    1.0,
                    grip([cup[0] - 0.08, cup[1] + 0.04, cup[2] + 0.25], turn, 0.7),
                ),
                Step::turn(2.0, -turn).with_hand(CARRY),
                Step::walk(2.0, -0.4),
            ]);
        }
        Task::TurnOffTheLight => {
            objects = Vec::new();
            let [sy, sz] = layout::SWITCH_YZ;
            let switch = [layout::BACK_WALL_X - 0.012, sy, sz];
            // Head for a stand in front of the switch, then face the wall.
            let stand = [layout::BACK_WALL_X - 0.5, sy - 0.2];
            let (dx, dy) = (stand[0] - start.x_m, stand[1] - start.y_m);
            let heading = dy.atan2(dx);
            steps.extend([
                Step::turn(1.2, heading - start.yaw_rad).with_hand(CARRY),
                Step::walk(3.2, (dx * dx + dy * dy).sqrt()),
                Step::turn(1.2, -heading),
            ]);
            steps.extend(press_switch(switch));
            steps.extend([
                Step::hand(
                    1.0,
                    grip(
                        [switch[0] - 0.12, switch[1] - 0.03, switch[2] - 0.05],
                        0.1,
                        0.3,
                    ),
                ),
                Step::hand(1.0, CARRY).with_gripper(1.0),
                Step::walk(2.0, -0.4),
            ]);
        }
        Task::BookPlacement => {
            let book = [2.17 + j(rng, 0.02), -0.2 + j(rng, 0.02), top_a + 0.015];
            let target = [1.86 + j(rng, 0.02), -1.02 + j(rng, 0.02), top_b + 0.015];
            objects = vec![world::object(
                "book",
                book,
                FRAC_PI_2 + j(rng, 0.09),
                [0.21, 0.15, 0.03],
                [60, 60, 180],
            )?];
            steps.extend(pick_and_place_on_table_b(
                "book", approach, book, target, 1.0, 0.25,
            ));
        }
        Task::HouseholdManipulation => {
            let cup = [2.16 + j(rng, 0.02), -0.3 + j(rng, 0.02), top_a + 0.05];
            let target = [1.9 + j(rng, 0.02), -1.0 + j(rng, 0.02), top_b + 0.05];
            objects = vec![world::object(
                "cup",
                cup,
                j(rng, 0.09),
                [0.08, 0.08, 0.10],
                [200, 120, 40],
            )?];
            let [sy, sz] = layout::SWITCH_YZ;
            let switch = [layout::BACK_WALL_X - 0.012, sy, sz];
            steps.extend(pick_and_place_on_table_b(
                "cup", approach, cup, target, 0.9, 0.4,
            ));
            steps.extend([
                // Then over to the switch: left along the table's front, and face the wall.
                Step::turn(1.2, FRAC_PI_2),
                Step::walk(2.5, (sy - 0.2) - (start.y_m)),
                Step::turn(1.2, -FRAC_PI_2),
                Step::walk(1.5, (layout::BACK_WALL_X - 0.5) - stand_x),
            ]);
            steps.extend(press_switch(switch));
            steps.extend([
                Step::hand(1.0, CARRY).with_gripper(1.0),
                Step::walk(2.0, -0.4),
            ]);
        }
    }
    steps.extend([Step::hand(2.0, show_board()), Step::wait(0.5)]);
    Ok(TaskScript {
        task,
        start,
        objects,
        steps,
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
    fn scripts_last_a_human_while() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for t in Task::ALL {
            let s = script(t, &mut rng).unwrap();
            let d = s.nominal_duration_s();
            assert!((15.0..60.0).contains(&d), "{t}: {d} s");
        }
    }
}
