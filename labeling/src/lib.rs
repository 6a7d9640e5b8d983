//! Labeling: the action representation (paper §IV-A) and the labels built with it.
//!
//! ## Concepts
//!
//! ### One codec
//! [`encode`] turns two consecutive [`State`]s into the [`Action`] between them; [`step`] and
//! [`decode`] integrate actions from a state. Labeling encodes with it and deployment decodes
//! with it, so labels and execution cannot drift apart. A state is the base SE(2) pose relative
//! to the session's first frame, the hand pose (chest-relative for the paper's variant) and the
//! gripper; an action is the base increment in the base frame, the hand translation and
//! rotation increments (`q_{t+1} = Δq ⊗ q_t`, `Δq_w ≥ 0`) and the gripper target — 11 numbers
//! each (see [`codec`]).
//!
//! ### Labels
//! [`label_session`] projects the base path onto unicycle motion first (paper eq. 5: forward
//! speed and yaw rate kept, lateral speed dropped and measured), then encodes. [`chunk`] cuts
//! `T_p` actions with a validity mask; [`Normalizer`] maps each dimension to `[-1, 1]`, its scale
//! floored at the dimension's physical noise and a constant dimension fixed. [`delta_state`] is
//! the one definition of `Δs_{t-1}` labels and deployment share.
//!
//! ### Task segments
//! A session's record may mark where the task starts and ends (`task_start_ns`,
//! `task_end_ns`: the calibration gesture around it anchors the session but is not a
//! training target); [`build_label_set`] labels only that segment.
#![warn(missing_docs)]

mod build;
pub mod codec;
mod labels;

pub use crate::{
    build::{Error, LABELING_VERSION, LabelSetSummary, build_label_set, grid_period_s},
    codec::{
        ACTION_NAMES, Action, DIM, STATE_NAMES, State, decode, encode, encode_trajectory, step,
    },
    labels::{
        ACTION_FLOOR, CONSTANT_RANGE, FrameInput, Normalizer, STATE_FLOOR, SessionLabels, Stats,
        Variant, chunk, delta_state, label_session, level_frame, level_from_base,
    },
};

/// Prediction horizon `T_p` (paper §IV-A). Default chunk length.
pub const HORIZON: usize = 16;
/// Execution horizon `T_a`.
pub const EXECUTED: usize = 8;
