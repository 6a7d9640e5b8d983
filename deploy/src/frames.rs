//! The hand frame of each label variant at deployment (labeling's [`Variant`]): the robot
//! measures the wrist camera in the body camera frame, which is the chest variant's state;
//! the global variant's is the wrist camera in the level frame `L_0` at the body camera's
//! centre at the episode's start (what labeling's `level_frame` is at a session's first
//! frame):
//!
//! ```text
//! T^{L_0}_{C_h} = T^{L_0}_{L_t} · T^{L}_{C_c} · T^{C_c}_{C_h}
//!   T^{L_0}_{L_t}  the base relative to the start, lifted to 3D (same height)
//!   T^{L}_{C_c}    the body camera's tilt (Mount::level_from_chest)
//! ```
//!
//! A global waypoint's hand goes back to an arm target through the base where the robot is
//! now: the hand is held in the world while the base moves under it.

use mumi_kinematics::{Isometry3, Se2};
use mumi_labeling::{Variant, level_from_base};

use crate::config::Mount;

/// The policy's hand pose of a measured `chest_from_hand` with the base at `base_rel`
/// (relative to the episode's start).
pub fn policy_hand(
    variant: Variant,
    base_rel: &Se2,
    chest_from_hand: &Isometry3<f64>,
    mount: &Mount,
) -> Isometry3<f64> {
    match variant {
        Variant::Chest => *chest_from_hand,
        Variant::Global => {
            level_from_base(base_rel) * mount.level_from_chest.isometry() * chest_from_hand
        }
    }
}

/// The `chest_from_hand` arm target of a policy hand pose with the base at `base_rel`.
pub fn chest_hand(
    variant: Variant,
    base_rel: &Se2,
    policy_hand: &Isometry3<f64>,
    mount: &Mount,
) -> Isometry3<f64> {
    match variant {
        Variant::Chest => *policy_hand,
        Variant::Global => {
            (level_from_base(base_rel) * mount.level_from_chest.isometry()).inverse() * policy_hand
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::{Translation3, UnitQuaternion};

    #[test]
    fn global_hands_go_there_and_back_and_stay_put_as_the_base_moves() {
        let m = Mount::default();
        let hand = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, 0.4),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 0.1),
        );
        let base = Se2::new(0.5, -0.2, 0.4);
        for v in [Variant::Chest, Variant::Global] {
            let p = policy_hand(v, &base, &hand, &m);
            let back = chest_hand(v, &base, &p, &m);
            assert!((back.translation.vector - hand.translation.vector).norm() < 1e-12);
        }
        assert_eq!(policy_hand(Variant::Chest, &base, &hand, &m), hand);
        // Global: the same world hand with the base 10 cm further on is 10 cm nearer.
        let p = policy_hand(Variant::Global, &base, &hand, &m);
        let ahead = base * Se2::new(0.1, 0.0, 0.0);
        let near = chest_hand(Variant::Global, &ahead, &p, &m);
        let level = m.level_from_chest.isometry();
        let d = (level * near).translation.vector - (level * hand).translation.vector;
        assert!(
            (d - nalgebra::Vector3::new(-0.1, 0.0, 0.0)).norm() < 1e-12,
            "{d}"
        );
    }
}
