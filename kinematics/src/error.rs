/// What can go wrong building kinematic objects from data.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A trajectory's stamps must increase strictly.
    #[error("stamps must increase strictly: {prev_ns} ns then {next_ns} ns at index {index}")]
    StampsNotIncreasing {
        /// The index of the offending stamp.
        index: usize,
        /// The stamp before it, ns.
        prev_ns: i64,
        /// The offending stamp, ns.
        next_ns: i64,
    },
    /// Stamps and poses of a trajectory differ in length.
    #[error("{stamps} stamps but {poses} poses")]
    LengthMismatch {
        /// Number of stamps.
        stamps: usize,
        /// Number of poses.
        poses: usize,
    },
    /// A quaternion of (near) zero or non-finite norm cannot be a rotation.
    #[error("quaternion (w={w}, x={x}, y={y}, z={z}) has no usable norm")]
    DegenerateQuaternion {
        /// Scalar part.
        w: f64,
        /// Vector part, x.
        x: f64,
        /// Vector part, y.
        y: f64,
        /// Vector part, z.
        z: f64,
    },
    /// Savitzky-Golay needs an odd window longer than its polynomial order.
    #[error(
        "Savitzky-Golay window {window} with order {order}: the window must be odd and > order"
    )]
    BadSavgol {
        /// Window length in samples.
        window: usize,
        /// Polynomial order.
        order: usize,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
