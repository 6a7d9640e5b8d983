//! The paper's four tasks (§V-A) by name: what the command line, the session metadata and
//! the catalog call them. Their layouts are in [`crate::scene`], their operator scripts in
//! [`crate::tasks`].

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A task of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(
    feature = "clap",
    derive(clap::ValueEnum),
    value(rename_all = "snake_case")
)]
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
