//! Frame conventions of Mobile UMI, and the SE(2)/SE(3)/SO(3) helpers nalgebra lacks.
//!
//! ## Concepts
//!
//! ### Transforms
//! `T^A_B` maps coordinates from frame `B` into frame `A` (paper §III-C); in code it is named
//! `a_from_b: Isometry3<f64>` and transforms compose right to left:
//!
//! ```
//! use mumi_kinematics::{Isometry3, Translation3, UnitQuaternion};
//! let world_from_chest: Isometry3<f64> =
//!     Isometry3::from_parts(Translation3::new(1.0, 0.0, 1.3), UnitQuaternion::identity());
//! let chest_from_hand = Isometry3::translation(0.2, 0.0, 0.4);
//! let world_from_hand = world_from_chest * chest_from_hand;
//! assert!((world_from_hand.translation.vector.x - 1.2).abs() < 1e-12);
//! ```
//!
//! ### Frames
//! ```text
//! W_c  chest VIO world: gravity-aligned, z up — the common frame of a session
//!  ├── I_c  chest IMU         (VIO output T^{W_c}_{I_c}(t))
//!  │    └── C_c  chest camera optical frame (x right, y down, z forward; extrinsic T^{I_c}_{C_c})
//!  ├── W_h  hand VIO world    (anchored by the ChArUco board: T^{W_c}_{W_h})
//!  │    └── I_h ── C_h  hand IMU and camera
//!  └── tag  the static ChArUco board
//! ```
//! The base pose is the SE(2) projection of the chest camera pose: its centre on the ground
//! plane and the heading of its optical axis ([`Se2::from_camera_pose`]).
//!
//! ### Units and storage
//! SI units (m, rad, s); timestamps are `i64` nanoseconds. Stored quaternions are `(w, x, y, z)`
//! ([`quat_to_wxyz`], [`quat_from_wxyz`]); rotation increments use the hemisphere `w >= 0`
//! ([`hemisphere`]).
//!
//! ### Modules
//! - [`Se2`], [`d_se2`]: planar poses, composition and the turning-radius distance.
//! - [`d_so3`], [`hemisphere`]: rotation distance and sign convention.
//! - [`Trajectory`], [`interpolate`]: timed SE(3) poses, lerp + slerp at arbitrary times.
//! - [`SavitzkyGolay`]: polynomial smoothing of scalar and pose sequences.
//! - [`project_nonholonomic`], [`UnicycleStep`]: a planar path as a differential drive can
//!   follow it (paper eq. 5).
#![warn(missing_docs)]

mod error;
mod interp;
mod savgol;
mod se2;
mod so3;
mod stats;
mod unicycle;

pub use crate::{
    error::{Error, Result},
    interp::{Trajectory, interpolate},
    savgol::SavitzkyGolay,
    se2::{Se2, d_se2, wrap_angle},
    so3::{d_so3, hemisphere, quat_from_wxyz, quat_to_wxyz},
    stats::quantile,
    unicycle::{UnicycleStep, lateral_speed_q99_mps, lateral_speeds_mps, project_nonholonomic},
};
pub use nalgebra::{
    Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector2, Vector3,
};
