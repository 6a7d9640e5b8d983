//! AgileX Tracer 2.0 base over CAN (AgileX protocol v2; 500 kbit/s; multi-byte fields
//! big-endian).
//!
//! ```text
//! 0x421  control mode        [mode: 0x01 CAN command]
//! 0x111  motion command      [v i16 mm/s][ω i16 0.001 rad/s][lateral i16 mm/s][steer i16 0.001 rad]
//!                            sent at ≥ 50 Hz, or the base stops
//! 0x211  system state        [vehicle state][control mode][battery u16 0.1 V][error u16][-][count]
//! 0x221  motion state        [v i16 mm/s][ω i16 0.001 rad/s][lateral i16][steer i16]
//! 0x311  odometry            [left i32 mm][right i32 mm]
//! ```

use crate::can::{CanFrame, get_i16, get_i32, get_u16, put_i16, sat_i16};

/// Control-mode frame id.
pub const CONTROL_MODE_ID: u16 = 0x421;
/// Motion-command frame id.
pub const MOTION_COMMAND_ID: u16 = 0x111;
/// System-state feedback id.
pub const SYSTEM_STATE_ID: u16 = 0x211;
/// Motion-state feedback id.
pub const MOTION_STATE_ID: u16 = 0x221;
/// Wheel-odometry feedback id.
pub const ODOMETRY_ID: u16 = 0x311;
/// Bit rate of the base's bus.
pub const BITRATE: u32 = 500_000;
/// The base stops unless motion commands come at least this often, Hz.
pub const MIN_COMMAND_HZ: f64 = 50.0;

/// Puts the base under CAN command (`0x421`, mode 1).
pub fn enable_can_control() -> CanFrame {
    CanFrame::new(CONTROL_MODE_ID, [0x01, 0, 0, 0, 0, 0, 0, 0])
}

/// A motion command: forward speed, m/s, and yaw rate, rad/s (a differential drive has no
/// lateral speed or steering).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCommand {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s (counter-clockwise positive).
    pub omega_radps: f64,
}

impl MotionCommand {
    /// The `0x111` frame (values rounded to the protocol's mm/s and mrad/s, saturated).
    pub fn encode(&self) -> CanFrame {
        let mut b = [0u8; 8];
        put_i16(&mut b, 0, sat_i16(self.v_mps * 1e3));
        put_i16(&mut b, 2, sat_i16(self.omega_radps * 1e3));
        CanFrame::new(MOTION_COMMAND_ID, b)
    }

    /// Reads a `0x111` frame back.
    pub fn decode(f: &CanFrame) -> Option<Self> {
        (f.id == MOTION_COMMAND_ID).then(|| {
            let b = f.data8();
            Self {
                v_mps: f64::from(get_i16(&b, 0)) * 1e-3,
                omega_radps: f64::from(get_i16(&b, 2)) * 1e-3,
            }
        })
    }
}

/// What the base reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Feedback {
    /// `0x211`.
    System {
        /// 0 normal, 1 emergency stop, 2 exception.
        vehicle_state: u8,
        /// 0 standby, 1 CAN command, 3 remote control.
        control_mode: u8,
        /// Battery, V.
        battery_v: f64,
        /// Error bits.
        error_code: u16,
    },
    /// `0x221`.
    Motion {
        /// Forward speed, m/s.
        v_mps: f64,
        /// Yaw rate, rad/s.
        omega_radps: f64,
    },
    /// `0x311`.
    Odometry {
        /// Left wheel travel, m.
        left_m: f64,
        /// Right wheel travel, m.
        right_m: f64,
    },
}

impl Feedback {
    /// Decodes a base feedback frame; `None` for other ids.
    pub fn decode(f: &CanFrame) -> Option<Self> {
        let b = f.data8();
        match f.id {
            SYSTEM_STATE_ID => Some(Self::System {
                vehicle_state: b[0],
                control_mode: b[1],
                battery_v: f64::from(get_u16(&b, 2)) * 0.1,
                error_code: get_u16(&b, 4),
            }),
            MOTION_STATE_ID => Some(Self::Motion {
                v_mps: f64::from(get_i16(&b, 0)) * 1e-3,
                omega_radps: f64::from(get_i16(&b, 2)) * 1e-3,
            }),
            ODOMETRY_ID => Some(Self::Odometry {
                left_m: f64::from(get_i32(&b, 0)) * 1e-3,
                right_m: f64::from(get_i32(&b, 4)) * 1e-3,
            }),
            _ => None,
        }
    }

    /// The frame of this feedback (what the base would send; for tests and simulators).
    pub fn encode(&self) -> CanFrame {
        let mut b = [0u8; 8];
        match *self {
            Self::System {
                vehicle_state,
                control_mode,
                battery_v,
                error_code,
            } => {
                b[0] = vehicle_state;
                b[1] = control_mode;
                b[2..4].copy_from_slice(&((battery_v * 10.0).round() as u16).to_be_bytes());
                b[4..6].copy_from_slice(&error_code.to_be_bytes());
                CanFrame::new(SYSTEM_STATE_ID, b)
            }
            Self::Motion { v_mps, omega_radps } => {
                put_i16(&mut b, 0, sat_i16(v_mps * 1e3));
                put_i16(&mut b, 2, sat_i16(omega_radps * 1e3));
                CanFrame::new(MOTION_STATE_ID, b)
            }
            Self::Odometry { left_m, right_m } => {
                b[0..4].copy_from_slice(&crate::can::sat_i32(left_m * 1e3).to_be_bytes());
                b[4..8].copy_from_slice(&crate::can::sat_i32(right_m * 1e3).to_be_bytes());
                CanFrame::new(ODOMETRY_ID, b)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enable_frame_bytes() {
        let f = enable_can_control();
        assert_eq!(
            (f.id, f.data.as_slice()),
            (0x421, &[1u8, 0, 0, 0, 0, 0, 0, 0][..])
        );
    }

    #[test]
    fn motion_command_bytes() {
        // 0.3 m/s = 300 mm/s = 0x012C; −0.2 rad/s = −200 = 0xFF38.
        let f = MotionCommand {
            v_mps: 0.3,
            omega_radps: -0.2,
        }
        .encode();
        assert_eq!(f.id, 0x111);
        assert_eq!(f.data, vec![0x01, 0x2C, 0xFF, 0x38, 0, 0, 0, 0]);
        let back = MotionCommand::decode(&f).unwrap();
        assert!((back.v_mps - 0.3).abs() < 1e-12 && (back.omega_radps + 0.2).abs() < 1e-12);
        // Saturates instead of wrapping.
        let f = MotionCommand {
            v_mps: 100.0,
            omega_radps: -100.0,
        }
        .encode();
        assert_eq!(f.data[..4], [0x7F, 0xFF, 0x80, 0x00]);
    }

    #[test]
    fn feedback_bytes() {
        // System: normal, CAN mode, 25.6 V = 256 = 0x0100, error 0x0002.
        let sys = CanFrame::new(0x211, [0x00, 0x01, 0x01, 0x00, 0x00, 0x02, 0x00, 0x07]);
        assert_eq!(
            Feedback::decode(&sys),
            Some(Feedback::System {
                vehicle_state: 0,
                control_mode: 1,
                battery_v: 25.6,
                error_code: 2
            })
        );
        // Motion: −1.5 m/s = −1500 = 0xFA24; 0.5 rad/s = 500 = 0x01F4.
        let m = CanFrame::new(0x221, [0xFA, 0x24, 0x01, 0xF4, 0, 0, 0, 0]);
        let Some(Feedback::Motion { v_mps, omega_radps }) = Feedback::decode(&m) else {
            panic!("not motion");
        };
        assert!((v_mps + 1.5).abs() < 1e-12 && (omega_radps - 0.5).abs() < 1e-12);
        assert_eq!(Feedback::decode(&m).unwrap().encode(), m);
        // Odometry: left 1234 mm = 0x000004D2, right −1 mm = 0xFFFFFFFF.
        let o = CanFrame::new(0x311, [0, 0, 0x04, 0xD2, 0xFF, 0xFF, 0xFF, 0xFF]);
        let Some(Feedback::Odometry { left_m, right_m }) = Feedback::decode(&o) else {
            panic!("not odometry");
        };
        assert!((left_m - 1.234).abs() < 1e-12 && (right_m + 0.001).abs() < 1e-12);
        assert_eq!(Feedback::decode(&o).unwrap().encode(), o);
        assert_eq!(
            Feedback::decode(&sys).unwrap().encode(),
            CanFrame::new(0x211, [0, 1, 1, 0, 0, 2, 0, 0])
        );
        assert!(Feedback::decode(&CanFrame::new(0x123, [0; 8])).is_none());
    }
}
