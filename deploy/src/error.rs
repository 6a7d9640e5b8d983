//! The crate's error.

use std::path::PathBuf;

/// What can go wrong deploying.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A CAN interface failed.
    #[error("CAN interface {iface}")]
    Can {
        /// The interface.
        iface: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A frame that cannot be sent.
    #[error("CAN interface {iface}: {reason}")]
    BadFrame {
        /// The interface.
        iface: String,
        /// What is wrong.
        reason: String,
    },
    /// A file that could not be read or written.
    #[error("cannot access {path:?}")]
    Io {
        /// The I/O error.
        #[source]
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// A robot config that does not load.
    #[error("robot config {path:?}: {reason}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Actions labelled on another grid than the robot's control period.
    #[error("the labels step every {labels_s} s but the robot is controlled every {control_s} s: set control_hz = {} in the robot config", 1.0 / labels_s)]
    GridPeriod {
        /// The labels' grid period, s.
        labels_s: f64,
        /// The robot's control period, s.
        control_s: f64,
    },
    /// A latency that cannot be split.
    #[error("latency {total_s} s: expected a finite latency of 0 s or more")]
    Latency {
        /// The total asked for, s.
        total_s: f64,
    },
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] mumi_training::Error),
    /// The simulated robot failed.
    #[error(transparent)]
    Sim(#[from] mumi_sim::Error),
    /// A replay source that cannot be served.
    #[error("replay of session {session:?}: {reason}")]
    Replay {
        /// The session.
        session: String,
        /// What is wrong.
        reason: String,
    },
    /// The catalog failed.
    #[error(transparent)]
    Catalog(#[from] mumi_catalog::Error),
    /// A camera that does not open or gives no frame.
    #[error("camera {source_name:?}: {reason}")]
    Camera {
        /// The capture source.
        source_name: String,
        /// What is wrong.
        reason: String,
    },
    /// A trained run that cannot be deployed as it is.
    #[error("run {run:?}: {reason}")]
    Run {
        /// The run folder.
        run: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// The robot reported a fault or stopped answering.
    #[error("robot: {reason}")]
    Robot {
        /// What happened.
        reason: String,
    },
}
