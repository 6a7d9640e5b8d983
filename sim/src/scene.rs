//! A task's scene as the paper's protocol sets it (§V-A): one nominal layout per task, the
//! objects reset to nominal with a human's placement imprecision (±2 cm, ±5°) before every
//! demonstration and every trial, the start drawn within 10 cm and ±15° of the nominal one,
//! and the task's sub-goals defined by the layout (where the tea bag goes, where the book
//! goes, which switch is pressed) rather than by any one demonstration.
//!
//! A [`SceneSpec`] is plain data: a session records it in its metadata (the `scene` key of
//! the `mumi.session` record, JSON), the catalog keeps it, and replay and evaluation rebuild
//! exactly that scene from it. Frames: everything in the room frame `G` (gravity-aligned,
//! z up, metres, radians).

use std::f64::consts::{FRAC_PI_2, PI};

use mumi_kinematics::Se2;
use nalgebra::Vector3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::task::Task;
use crate::world::{self, Object, layout};
use crate::{Error, Result};

/// How far the start is drawn from the nominal one: uniform in a disc and in a heading
/// interval (§V-A: 10 cm, ±15°).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartJitter {
    /// Disc radius, m.
    pub radius_m: f64,
    /// Heading half-range, rad.
    pub heading_rad: f64,
}

impl StartJitter {
    /// The paper's trial starts: 10 cm, ±15°.
    pub const PAPER: StartJitter = StartJitter {
        radius_m: 0.10,
        heading_rad: 15.0 * PI / 180.0,
    };
    /// No jitter.
    pub const NONE: StartJitter = StartJitter {
        radius_m: 0.0,
        heading_rad: 0.0,
    };

    /// `nominal` moved by a draw from `rng`.
    pub fn draw(&self, nominal: Se2, rng: &mut impl Rng) -> Se2 {
        let r = self.radius_m * rng.random::<f64>().sqrt();
        let a = rng.random_range(0.0..2.0 * PI);
        let h = rng.random_range(-1.0..=1.0) * self.heading_rad;
        Se2::new(
            nominal.x_m + r * a.cos(),
            nominal.y_m + r * a.sin(),
            nominal.yaw_rad + h,
        )
    }
}

/// A human's reset of an object to its nominal pose (§V-A: ±2 cm, ±5°), uniform.
pub const RESET_JITTER_M: f64 = 0.02;
/// See [`RESET_JITTER_M`], rad.
pub const RESET_JITTER_RAD: f64 = 5.0 * PI / 180.0;

/// Where an object stands, `G`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// The object (`tea_bag`, `cup`, `book`).
    pub name: String,
    /// Box centre, m.
    pub xyz_m: [f64; 3],
    /// Heading about +z, rad.
    pub yaw_rad: f64,
}

/// A sub-goal of a task, in the order a task reaches them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Goal {
    /// The object is held in the gripper.
    Grasp {
        /// The object.
        object: String,
    },
    /// The object is released with its centre within `tolerance_m` of `at_m` horizontally
    /// and within `height_tolerance_m` vertically.
    Place {
        /// The object.
        object: String,
        /// Where it goes: what it is put on or in (`cup`, `mat`).
        onto: String,
        /// The target centre, `G`, m.
        at_m: [f64; 3],
        /// Horizontal tolerance, m.
        tolerance_m: f64,
        /// Vertical tolerance, m.
        height_tolerance_m: f64,
    },
    /// The gripper's fingertip point comes within `tolerance_m` of `at_m`.
    Press {
        /// What is pressed.
        name: String,
        /// The point to touch, `G`, m.
        at_m: [f64; 3],
        /// Tolerance, m.
        tolerance_m: f64,
    },
}

impl Goal {
    /// A short name for reports, e.g. `grasp tea_bag`, `place book on mat`, `press switch`.
    pub fn label(&self) -> String {
        match self {
            Goal::Grasp { object } => format!("grasp {object}"),
            Goal::Place { object, onto, .. } => {
                let prep = if onto == "cup" { "in" } else { "on" };
                format!("place {object} {prep} {onto}")
            }
            Goal::Press { name, .. } => format!("press {name}"),
        }
    }
}

/// A task's scene: what a demonstration or a trial is set in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneSpec {
    /// The task.
    pub task: Task,
    /// The seed the scene (and, for a session, everything else) was drawn from.
    pub seed: u64,
    /// Where the operator or robot starts: base pose in `G`.
    pub start: Se2,
    /// The movable objects.
    pub objects: Vec<Placement>,
    /// The sub-goals, in task order.
    pub goals: Vec<Goal>,
}

/// Box size (x, y, z, m) and colour (BGR) of a task object.
fn object_look(name: &str) -> Option<([f64; 3], [u8; 3])> {
    match name {
        "tea_bag" => Some(([0.06, 0.05, 0.02], [40, 170, 230])),
        "cup" => Some(([0.08, 0.08, 0.10], [200, 120, 40])),
        "book" => Some(([0.21, 0.15, 0.03], [60, 60, 180])),
        _ => None,
    }
}

/// The light switch's key face, `G`, m: what a press touches.
pub fn switch_key_m() -> [f64; 3] {
    let [sy, sz] = layout::SWITCH_YZ;
    [layout::BACK_WALL_X - 0.008, sy, sz]
}

impl SceneSpec {
    /// The nominal layout of `task`: the objects where a reset puts them on average, the
    /// nominal start.
    pub fn nominal(task: Task, seed: u64) -> Self {
        let top_a = layout::TABLE_A.2;
        let top_b = layout::TABLE_B.2;
        let place = |name: &str, xyz_m: [f64; 3], yaw_rad: f64| Placement {
            name: name.into(),
            xyz_m,
            yaw_rad,
        };
        let press = Goal::Press {
            name: "switch".into(),
            at_m: switch_key_m(),
            tolerance_m: 0.025,
        };
        let grasp = |o: &str| Goal::Grasp { object: o.into() };
        let [mx, my] = layout::MAT_XY;
        let (objects, goals) = match task {
            Task::TeaBagPlacement => {
                let cup = [2.16, -0.32, top_a + 0.05];
                (
                    vec![
                        place("tea_bag", [2.15, 0.05, top_a + 0.01], 0.0),
                        place("cup", cup, 0.0),
                    ],
                    vec![
                        grasp("tea_bag"),
                        Goal::Place {
                            object: "tea_bag".into(),
                            onto: "cup".into(),
                            at_m: [cup[0], cup[1], cup[2] + 0.05],
                            tolerance_m: 0.035,
                            height_tolerance_m: 0.08,
                        },
                    ],
                )
            }
            Task::TurnOffTheLight => (Vec::new(), vec![press]),
            Task::BookPlacement => (
                vec![place("book", [2.17, -0.2, top_a + 0.015], FRAC_PI_2)],
                vec![
                    grasp("book"),
                    Goal::Place {
                        object: "book".into(),
                        onto: "mat".into(),
                        at_m: [mx, my, top_b + 0.015],
                        tolerance_m: 0.05,
                        height_tolerance_m: 0.05,
                    },
                ],
            ),
            Task::HouseholdManipulation => (
                vec![place("cup", [2.16, -0.3, top_a + 0.05], 0.0)],
                vec![
                    grasp("cup"),
                    Goal::Place {
                        object: "cup".into(),
                        onto: "mat".into(),
                        at_m: [mx, my, top_b + 0.05],
                        tolerance_m: 0.05,
                        height_tolerance_m: 0.05,
                    },
                    press,
                ],
            ),
        };
        Self {
            task,
            seed,
            start: Se2::new(layout::START_XY[0], layout::START_XY[1], 0.0),
            objects,
            goals,
        }
    }

    /// The scene of a demonstration or a trial: the nominal layout with every object reset
    /// by hand (±2 cm, ±5°) and the start drawn by `start`, from `rng`. A goal on an object
    /// (the cup the tea bag goes in) moves with it.
    pub fn draw(task: Task, seed: u64, start: StartJitter, rng: &mut impl Rng) -> Self {
        let mut s = Self::nominal(task, seed);
        for o in &mut s.objects {
            let before = o.xyz_m;
            o.xyz_m[0] += rng.random_range(-RESET_JITTER_M..=RESET_JITTER_M);
            o.xyz_m[1] += rng.random_range(-RESET_JITTER_M..=RESET_JITTER_M);
            o.yaw_rad += rng.random_range(-RESET_JITTER_RAD..=RESET_JITTER_RAD);
            let moved = [o.xyz_m[0] - before[0], o.xyz_m[1] - before[1]];
            for g in &mut s.goals {
                if let Goal::Place { onto, at_m, .. } = g
                    && *onto == o.name
                {
                    at_m[0] += moved[0];
                    at_m[1] += moved[1];
                }
            }
        }
        s.start = start.draw(s.start, rng);
        s
    }

    /// The placement of an object.
    pub fn placement(&self, name: &str) -> Option<&Placement> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The renderable objects.
    pub fn objects(&self) -> Result<Vec<Object>> {
        self.objects
            .iter()
            .map(|p| {
                let (size, bgr) = object_look(&p.name).ok_or_else(|| Error::Scene {
                    reason: format!("unknown object {:?}", p.name),
                })?;
                world::object(&p.name, p.xyz_m, p.yaw_rad, size, bgr)
            })
            .collect()
    }

    /// The JSON a session's metadata records.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parses [`to_json`](Self::to_json)'s output.
    pub fn from_json(text: &str) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| Error::Scene {
            reason: format!("scene record does not parse: {e}"),
        })
    }

    /// The goal point of each goal (`G`, m): a place's target, a press's point, a grasp's
    /// object.
    pub fn goal_point(&self, goal: &Goal) -> Option<Vector3<f64>> {
        match goal {
            Goal::Grasp { object } => self.placement(object).map(|p| Vector3::from(p.xyz_m)),
            Goal::Place { at_m, .. } | Goal::Press { at_m, .. } => Some(Vector3::from(*at_m)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn draws_stay_within_the_protocol_and_round_trip() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for task in Task::ALL {
            let nominal = SceneSpec::nominal(task, 0);
            for _ in 0..50 {
                let s = SceneSpec::draw(task, 9, StartJitter::PAPER, &mut rng);
                let d = nominal.start.between(&s.start);
                assert!(d.translation().norm() <= 0.1 + 1e-12);
                assert!(d.yaw_rad.abs() <= 15f64.to_radians() + 1e-12);
                for (a, b) in s.objects.iter().zip(&nominal.objects) {
                    assert!((a.xyz_m[0] - b.xyz_m[0]).abs() <= 0.02 + 1e-12);
                    assert!((a.xyz_m[1] - b.xyz_m[1]).abs() <= 0.02 + 1e-12);
                    assert!((a.yaw_rad - b.yaw_rad).abs() <= 5f64.to_radians() + 1e-12);
                    assert_eq!(a.xyz_m[2], b.xyz_m[2]);
                }
                assert_eq!(SceneSpec::from_json(&s.to_json()).unwrap(), s);
                assert_eq!(s.objects().unwrap().len(), s.objects.len());
            }
        }
        assert!(SceneSpec::from_json("{").is_err());
    }

    #[test]
    fn the_tea_bag_goes_where_the_cup_is() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let s = SceneSpec::draw(Task::TeaBagPlacement, 1, StartJitter::NONE, &mut rng);
        let cup = s.placement("cup").unwrap().xyz_m;
        let Goal::Place { at_m, .. } = &s.goals[1] else {
            panic!("{:?}", s.goals);
        };
        assert!((at_m[0] - cup[0]).abs() < 1e-12 && (at_m[1] - cup[1]).abs() < 1e-12);
        let labels: Vec<String> = s.goals.iter().map(Goal::label).collect();
        assert_eq!(labels, ["grasp tea_bag", "place tea_bag in cup"]);
        let h = SceneSpec::nominal(Task::HouseholdManipulation, 0);
        let labels: Vec<String> = h.goals.iter().map(Goal::label).collect();
        assert_eq!(labels, ["grasp cup", "place cup on mat", "press switch"]);
    }
}
