//! AgileX Piper arm over CAN (1 Mbit/s; multi-byte fields big-endian).
//!
//! ```text
//! 0x150  motion control 1    [emergency stop: 0x01 stop, 0x02 resume][track][teach][0 ×5]
//! 0x151  control mode        [ctrl mode: 0x01 CAN][move mode: 0x00 MOVE P][speed %][mit][dwell][install][0 0]
//! 0x152  end pose 1          [X i32 0.001 mm][Y i32 0.001 mm]
//! 0x153  end pose 2          [Z i32 0.001 mm][RX i32 0.001°]
//! 0x154  end pose 3          [RY i32 0.001°][RZ i32 0.001°]
//! 0x159  gripper             [stroke i32 0.001 mm][effort u16 0.001 N·m][code: 0x01 enable][set zero]
//! 0x471  motor enable        [motor: 7 all][flag: 0x02 enable, 0x01 disable][0 ×6]
//! 0x2A1  status feedback     [ctrl mode][arm status][mode][teach][motion status][trajectory][error u16]
//! 0x2A2-0x2A4  end pose feedback, as 0x152-0x154
//! 0x2A5-0x2A7  joint feedback    [joint i32 0.001°][joint i32 0.001°] for joints 1-2, 3-4, 5-6
//! 0x2A8  gripper feedback    [stroke i32 0.001 mm][effort i16 0.001 N·m][status][0]
//! ```
//! Rotations are the Piper's RX, RY, RZ Euler angles (fixed axes X, then Y, then Z).

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::can::{CanFrame, get_i16, get_i32, get_u16, put_i32, sat_i32};

/// Motion control 1 (emergency stop).
pub const MOTION_CTRL_1_ID: u16 = 0x150;
/// Control mode.
pub const CONTROL_MODE_ID: u16 = 0x151;
/// End pose X, Y.
pub const END_POSE_1_ID: u16 = 0x152;
/// End pose Z, RX.
pub const END_POSE_2_ID: u16 = 0x153;
/// End pose RY, RZ.
pub const END_POSE_3_ID: u16 = 0x154;
/// Gripper command.
pub const GRIPPER_ID: u16 = 0x159;
/// Motor enable.
pub const MOTOR_ENABLE_ID: u16 = 0x471;
/// Arm status feedback.
pub const STATUS_FEEDBACK_ID: u16 = 0x2A1;
/// First end-pose feedback (0x2A2-0x2A4).
pub const END_POSE_FEEDBACK_1_ID: u16 = 0x2A2;
/// First joint feedback (0x2A5-0x2A7).
pub const JOINT_FEEDBACK_12_ID: u16 = 0x2A5;
/// Gripper feedback.
pub const GRIPPER_FEEDBACK_ID: u16 = 0x2A8;
/// Bit rate of the arm's bus.
pub const BITRATE: u32 = 1_000_000;
/// The Piper's reach from its base, m.
pub const REACH_M: f64 = 0.627;

/// Enables (`true`) or disables all motors (`0x471`).
pub fn motor_enable(enable: bool) -> CanFrame {
    CanFrame::new(
        MOTOR_ENABLE_ID,
        [0x07, if enable { 0x02 } else { 0x01 }, 0, 0, 0, 0, 0, 0],
    )
}

/// CAN command mode with end-pose (MOVE P) targets at `speed_pct` of full speed (`0x151`).
pub fn end_pose_mode(speed_pct: u8) -> CanFrame {
    CanFrame::new(
        CONTROL_MODE_ID,
        [0x01, 0x00, speed_pct.min(100), 0, 0, 0, 0, 0],
    )
}

/// Emergency stop (`true`) or resume (`0x150`).
pub fn emergency_stop(stop: bool) -> CanFrame {
    CanFrame::new(
        MOTION_CTRL_1_ID,
        [if stop { 0x01 } else { 0x02 }, 0, 0, 0, 0, 0, 0, 0],
    )
}

/// An end-effector pose in the arm's base frame as the Piper takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndPose {
    /// Position, m.
    pub xyz_m: [f64; 3],
    /// RX, RY, RZ, rad (fixed-axis X-Y-Z Euler angles).
    pub rpy_rad: [f64; 3],
}

impl EndPose {
    /// From an isometry `arm_base_from_ee`.
    pub fn from_isometry(p: &Isometry3<f64>) -> Self {
        let (r, pi, y) = p.rotation.euler_angles();
        let t = p.translation.vector;
        Self {
            xyz_m: [t.x, t.y, t.z],
            rpy_rad: [r, pi, y],
        }
    }

    /// As an isometry `arm_base_from_ee`.
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.xyz_m;
        let [r, p, yaw] = self.rpy_rad;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, yaw),
        )
    }

    fn units(&self) -> [i32; 6] {
        let [x, y, z] = self.xyz_m.map(|v| sat_i32(v * 1e6)); // m → 0.001 mm
        let [r, p, w] = self.rpy_rad.map(|v| sat_i32(v.to_degrees() * 1e3)); // → 0.001°
        [x, y, z, r, p, w]
    }

    /// The three frames `0x152`-`0x154` of this target.
    pub fn encode(&self) -> [CanFrame; 3] {
        self.frames(END_POSE_1_ID)
    }

    /// The frames of this pose at ids `first`, `first + 1`, `first + 2`.
    pub fn frames(&self, first: u16) -> [CanFrame; 3] {
        let u = self.units();
        std::array::from_fn(|i| {
            let mut b = [0u8; 8];
            put_i32(&mut b, 0, u[2 * i]);
            put_i32(&mut b, 4, u[2 * i + 1]);
            CanFrame::new(first + i as u16, b)
        })
    }

    /// Assembles a pose from its three frames (command or feedback ids, in order).
    pub fn decode(frames: &[CanFrame; 3]) -> Option<Self> {
        let first = frames[0].id;
        if first != END_POSE_1_ID && first != END_POSE_FEEDBACK_1_ID {
            return None;
        }
        let mut u = [0i32; 6];
        for (i, f) in frames.iter().enumerate() {
            if f.id != first + i as u16 {
                return None;
            }
            let b = f.data8();
            u[2 * i] = get_i32(&b, 0);
            u[2 * i + 1] = get_i32(&b, 4);
        }
        Some(Self {
            xyz_m: [u[0], u[1], u[2]].map(|v| f64::from(v) * 1e-6),
            rpy_rad: [u[3], u[4], u[5]].map(|v| (f64::from(v) * 1e-3).to_radians()),
        })
    }
}

/// A gripper command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperCommand {
    /// Jaw stroke, m.
    pub stroke_m: f64,
    /// Effort limit, N·m.
    pub effort_nm: f64,
    /// Enable the gripper (else it is released).
    pub enable: bool,
}

impl GripperCommand {
    /// The `0x159` frame.
    pub fn encode(&self) -> CanFrame {
        let mut b = [0u8; 8];
        put_i32(&mut b, 0, sat_i32(self.stroke_m * 1e6));
        let effort = (self.effort_nm * 1e3)
            .round()
            .clamp(0.0, f64::from(u16::MAX)) as u16;
        b[4..6].copy_from_slice(&effort.to_be_bytes());
        b[6] = if self.enable { 0x01 } else { 0x00 };
        CanFrame::new(GRIPPER_ID, b)
    }

    /// Reads a `0x159` frame back.
    pub fn decode(f: &CanFrame) -> Option<Self> {
        (f.id == GRIPPER_ID).then(|| {
            let b = f.data8();
            Self {
                stroke_m: f64::from(get_i32(&b, 0)) * 1e-6,
                effort_nm: f64::from(get_u16(&b, 4)) * 1e-3,
                enable: b[6] == 0x01,
            }
        })
    }
}

/// What the arm reports, frame by frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Feedback {
    /// `0x2A1`.
    Status {
        /// Control mode (0x01 CAN command).
        ctrl_mode: u8,
        /// Arm status (0x00 normal, 0x01 emergency stop, …).
        arm_status: u8,
        /// Move mode.
        mode: u8,
        /// Motion status (0x00 reached, 0x01 moving).
        motion_status: u8,
        /// Error bits.
        error_code: u16,
    },
    /// One of `0x2A2`-`0x2A4`: two end-pose fields in the protocol's units (0.001 mm, 0.001°).
    EndPosePart {
        /// 0, 1 or 2 (X Y, Z RX, RY RZ).
        part: u8,
        /// The two raw fields.
        raw: [i32; 2],
    },
    /// One of `0x2A5`-`0x2A7`: two joints, rad.
    Joints {
        /// 0, 1 or 2 (joints 1-2, 3-4, 5-6).
        part: u8,
        /// The two angles, rad.
        rad: [f64; 2],
    },
    /// `0x2A8`.
    Gripper {
        /// Stroke, m.
        stroke_m: f64,
        /// Effort, N·m.
        effort_nm: f64,
        /// Status bits.
        status: u8,
    },
}

impl Feedback {
    /// Decodes an arm feedback frame; `None` for other ids.
    pub fn decode(f: &CanFrame) -> Option<Self> {
        let b = f.data8();
        match f.id {
            STATUS_FEEDBACK_ID => Some(Self::Status {
                ctrl_mode: b[0],
                arm_status: b[1],
                mode: b[2],
                motion_status: b[4],
                error_code: get_u16(&b, 6),
            }),
            0x2A2..=0x2A4 => Some(Self::EndPosePart {
                part: (f.id - 0x2A2) as u8,
                raw: [get_i32(&b, 0), get_i32(&b, 4)],
            }),
            0x2A5..=0x2A7 => Some(Self::Joints {
                part: (f.id - 0x2A5) as u8,
                rad: [get_i32(&b, 0), get_i32(&b, 4)].map(|v| (f64::from(v) * 1e-3).to_radians()),
            }),
            GRIPPER_FEEDBACK_ID => Some(Self::Gripper {
                stroke_m: f64::from(get_i32(&b, 0)) * 1e-6,
                effort_nm: f64::from(get_i16(&b, 4)) * 1e-3,
                status: b[6],
            }),
            _ => None,
        }
    }
}

/// Collects end-pose feedback parts into whole poses.
#[derive(Debug, Clone, Default)]
pub struct EndPoseAssembler {
    raw: [Option<[i32; 2]>; 3],
}

impl EndPoseAssembler {
    /// Adds a part; returns the pose once all three parts of a cycle have arrived.
    pub fn push(&mut self, part: u8, raw: [i32; 2]) -> Option<EndPose> {
        *self.raw.get_mut(part as usize)? = Some(raw);
        if let [Some(a), Some(b), Some(c)] = self.raw {
            self.raw = [None; 3];
            return Some(EndPose {
                xyz_m: [a[0], a[1], b[0]].map(|v| f64::from(v) * 1e-6),
                rpy_rad: [b[1], c[0], c[1]].map(|v| (f64::from(v) * 1e-3).to_radians()),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn setup_frames_bytes() {
        assert_eq!(motor_enable(true).data, vec![7, 2, 0, 0, 0, 0, 0, 0]);
        assert_eq!(motor_enable(false).data, vec![7, 1, 0, 0, 0, 0, 0, 0]);
        assert_eq!(motor_enable(true).id, 0x471);
        let m = end_pose_mode(50);
        assert_eq!(
            (m.id, m.data.as_slice()),
            (0x151, &[1u8, 0, 50, 0, 0, 0, 0, 0][..])
        );
        assert_eq!(end_pose_mode(200).data[2], 100);
        assert_eq!(emergency_stop(true).data[0], 1);
        assert_eq!(emergency_stop(false).data[0], 2);
        assert_eq!(emergency_stop(true).id, 0x150);
    }

    #[test]
    fn end_pose_bytes() {
        // X 0.25 m = 250 000 µm = 0x0003D090; Y −0.1 m = −100 000 = 0xFFFE7960;
        // Z 0.3 m = 0x000493E0; RX 180° = 180 000 = 0x0002BF20; RY −90° = 0xFFFEA070;
        // RZ 0.
        let p = EndPose {
            xyz_m: [0.25, -0.1, 0.3],
            rpy_rad: [180f64.to_radians(), -90f64.to_radians(), 0.0],
        };
        let f = p.encode();
        assert_eq!(
            f.iter().map(|f| f.id).collect::<Vec<_>>(),
            vec![0x152, 0x153, 0x154]
        );
        assert_eq!(
            f[0].data,
            vec![0x00, 0x03, 0xD0, 0x90, 0xFF, 0xFE, 0x79, 0x60]
        );
        assert_eq!(
            f[1].data,
            vec![0x00, 0x04, 0x93, 0xE0, 0x00, 0x02, 0xBF, 0x20]
        );
        assert_eq!(f[2].data, vec![0xFF, 0xFE, 0xA0, 0x70, 0, 0, 0, 0]);
        let back = EndPose::decode(&f).unwrap();
        for (a, b) in back.xyz_m.iter().zip(&p.xyz_m) {
            assert!((a - b).abs() < 1e-9);
        }
        for (a, b) in back.rpy_rad.iter().zip(&p.rpy_rad) {
            assert!((a - b).abs() < 1e-9);
        }
        // Feedback ids carry the same layout.
        let fb = p.frames(0x2A2);
        let mut asm = EndPoseAssembler::default();
        let mut got = None;
        for f in &fb {
            if let Some(Feedback::EndPosePart { part, raw }) = Feedback::decode(f) {
                got = asm.push(part, raw);
            }
        }
        let got = got.unwrap();
        assert!(
            (got.xyz_m[1] + 0.1).abs() < 1e-9 && (got.rpy_rad[1] + 90f64.to_radians()).abs() < 1e-9
        );
        assert!(EndPose::decode(&[f[1].clone(), f[0].clone(), f[2].clone()]).is_none());
    }

    #[test]
    fn isometry_round_trip() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.2, 0.1, 0.35),
            UnitQuaternion::from_euler_angles(0.3, -0.4, 1.2),
        );
        let back = EndPose::from_isometry(&iso).to_isometry();
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
    }

    #[test]
    fn gripper_bytes() {
        // 0.05 m = 50 000 µm = 0x0000C350; 1.0 N·m = 1000 = 0x03E8; enabled.
        let g = GripperCommand {
            stroke_m: 0.05,
            effort_nm: 1.0,
            enable: true,
        };
        let f = g.encode();
        assert_eq!(
            (f.id, f.data.clone()),
            (0x159, vec![0, 0, 0xC3, 0x50, 0x03, 0xE8, 0x01, 0x00])
        );
        let back = GripperCommand::decode(&f).unwrap();
        assert!((back.stroke_m - 0.05).abs() < 1e-12 && back.effort_nm == 1.0 && back.enable);
    }

    #[test]
    fn feedback_bytes() {
        let s = CanFrame::new(0x2A1, [0x01, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x10]);
        assert_eq!(
            Feedback::decode(&s),
            Some(Feedback::Status {
                ctrl_mode: 1,
                arm_status: 0,
                mode: 0,
                motion_status: 1,
                error_code: 0x10
            })
        );
        // Joints 3, 4: 90° = 90 000 = 0x00015F90, −45° = −45 000 = 0xFFFF5038.
        let j = CanFrame::new(0x2A6, [0x00, 0x01, 0x5F, 0x90, 0xFF, 0xFF, 0x50, 0x38]);
        let Some(Feedback::Joints { part, rad }) = Feedback::decode(&j) else {
            panic!("not joints");
        };
        assert_eq!(part, 1);
        assert!((rad[0] - 90f64.to_radians()).abs() < 1e-12);
        assert!((rad[1] + 45f64.to_radians()).abs() < 1e-12);
        // Gripper: 0.07 m = 70 000 = 0x00011170, effort −0.5 = −500 = 0xFE0C, status 0x40.
        let g = CanFrame::new(0x2A8, [0x00, 0x01, 0x11, 0x70, 0xFE, 0x0C, 0x40, 0x00]);
        let Some(Feedback::Gripper {
            stroke_m,
            effort_nm,
            status,
        }) = Feedback::decode(&g)
        else {
            panic!("not gripper");
        };
        assert!((stroke_m - 0.07).abs() < 1e-12 && (effort_nm + 0.5).abs() < 1e-12);
        assert_eq!(status, 0x40);
        assert!(Feedback::decode(&CanFrame::new(0x2A9, [0; 8])).is_none());
    }
}
