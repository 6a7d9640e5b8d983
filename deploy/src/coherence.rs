//! How a policy's draws for one observation become the chunk executed.
//!
//! A diffusion policy can draw several chunks per observation. Their mean
//! ([`mean_chunk`]) has the least spread, but when the draws disagree about the task's
//! phase (some still pushing the switch, some already coming back from it) the mean lands
//! between them: the household's press stopped 4.4 cm short of the key that way
//! (BENCHMARKS.md). The coherent consensus ([`coherent_chunk`]) first keeps a share of the
//! draws (half by default) whose rolled-out states lie nearest the plan the robot is
//! executing over the steps they share (eq. 6's cost, step by step), then averages those:
//! bidirectional decoding's backward coherence (Liu et al. 2024), with the mean of the
//! coherent draws instead of one of them, since on this simulator single draws are the
//! noisier choice. Its gripper form ([`gripper_coherent_chunk`]) keeps every draw whose
//! gripper agrees with the plan's within a band, so draws that differ only in where the
//! hand goes are all averaged.

use mumi_labeling::{Action, DIM, State, decode};

use crate::matching::MatchingWeights;

/// The mean of chunks, action by action in the codec's 11 numbers (the quaternion
/// renormalised; a rotation increment keeps `w ≥ 0`, so the halves of the double cover do
/// not cancel), as long as the shortest.
pub fn mean_chunk(chunks: &[Vec<Action>]) -> Vec<Action> {
    let n = chunks.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .map(|i| {
            let mut sum = [0.0; DIM];
            for c in chunks {
                for (s, v) in sum.iter_mut().zip(c[i].to_vec()) {
                    *s += v;
                }
            }
            let mean: Vec<f64> = sum.iter().map(|s| s / chunks.len() as f64).collect();
            Action::from_slice(&mean).unwrap_or(chunks[0][i])
        })
        .collect()
}

/// How far `draw`, rolled out from `start`, lies from `plan`: eq. 6's cost summed over the
/// steps both have, state `k` of the draw (after its action `k`) against `plan[k]` (the
/// plan's state one period later than the one before; `plan[0]` is the waypoint due one
/// period after `start`'s time). Zero when the plan is empty.
pub fn plan_distance(
    start: &State,
    draw: &[Action],
    plan: &[State],
    weights: &MatchingWeights,
) -> f64 {
    decode(start, draw)
        .iter()
        .zip(plan)
        .map(|(a, b)| weights.cost(a, b))
        .sum()
}

/// The mean of the draws nearest `plan` (see [`plan_distance`]): the `⌈keep · n⌉` of the
/// `n` with the least distance (at least one), ties in draw order. With an empty plan (the
/// first chunk, or after the robot ran dry) every draw counts.
pub fn coherent_chunk(
    start: &State,
    draws: &[Vec<Action>],
    plan: &[State],
    weights: &MatchingWeights,
    keep: f64,
) -> Vec<Action> {
    if plan.is_empty() {
        return mean_chunk(draws);
    }
    let mut by_distance: Vec<(f64, &Vec<Action>)> = draws
        .iter()
        .map(|d| (plan_distance(start, d, plan, weights), d))
        .collect();
    by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
    let kept: Vec<Vec<Action>> = by_distance
        .into_iter()
        .take(((keep * draws.len() as f64).ceil() as usize).clamp(1, draws.len()))
        .map(|(_, d)| d.clone())
        .collect();
    mean_chunk(&kept)
}

/// The largest difference between `draw`'s gripper targets and `plan`'s over the steps both
/// have (the draw's action `k` against `plan[k]`); 0 when the plan is empty.
pub fn gripper_deviation(draw: &[Action], plan: &[State]) -> f64 {
    draw.iter()
        .zip(plan)
        .map(|(a, s)| (a.gripper - s.gripper).abs())
        .fold(0.0, f64::max)
}

/// The mean of the draws whose gripper stays within `band` of `plan`'s at every step they
/// share (see [`gripper_deviation`]); of every draw when none does or the plan is empty.
pub fn gripper_coherent_chunk(draws: &[Vec<Action>], plan: &[State], band: f64) -> Vec<Action> {
    let kept: Vec<Vec<Action>> = draws
        .iter()
        .filter(|d| gripper_deviation(d, plan) <= band)
        .cloned()
        .collect();
    if kept.is_empty() {
        mean_chunk(draws)
    } else {
        mean_chunk(&kept)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mumi_kinematics::Se2;
    use nalgebra::{UnitQuaternion, Vector3};

    fn at_rest() -> State {
        State {
            base: Se2::identity(),
            hand_p_m: Vector3::new(0.0, 0.0, 0.5),
            hand_q: UnitQuaternion::identity(),
            gripper: 0.4,
        }
    }

    /// A draw that keeps descending with the gripper closed, one that opens at once, and
    /// the plan that says descend: the coherent chunk follows the descending draws only.
    #[test]
    fn the_draws_that_run_ahead_of_the_plan_are_outvoted() {
        let descend = Action {
            dp_m: Vector3::new(0.0, 0.01, 0.0),
            ..Action::hold(0.4)
        };
        let open = Action::hold(1.0);
        let draws = vec![
            vec![descend; 8],
            vec![open; 8],
            vec![descend; 8],
            vec![open; 8],
        ];
        let start = at_rest();
        let plan = decode(&start, &[descend; 5]);
        let w = MatchingWeights::default();
        assert!(plan_distance(&start, &draws[0], &plan, &w) < 1e-12);
        assert!(plan_distance(&start, &draws[1], &plan, &w) > 0.1);
        let c = coherent_chunk(&start, &draws, &plan, &w, 0.5);
        assert_eq!(c.len(), 8);
        for a in &c {
            assert!((a.gripper - 0.4).abs() < 1e-12, "{a:?}");
            assert!((a.dp_m.y - 0.01).abs() < 1e-12);
        }
        // Without a plan, all four: the gripper half open, half the descent.
        let m = coherent_chunk(&start, &draws, &[], &w, 0.5);
        assert!((m[0].gripper - 0.7).abs() < 1e-12);
        assert!((m[0].dp_m.y - 0.005).abs() < 1e-12);
    }

    /// Draws that open the gripper while the plan holds it are dropped, however near their
    /// hands; those that agree on it are all averaged, however far apart their hands.
    #[test]
    fn the_gripper_band_keeps_every_draw_that_agrees_on_the_gripper() {
        let reach = |dx: f64, g: f64| {
            vec![
                Action {
                    dp_m: Vector3::new(dx, 0.0, 0.0),
                    ..Action::hold(g)
                };
                6
            ]
        };
        let start = at_rest();
        let plan = decode(&start, &reach(0.01, 0.4)[..4]);
        let draws = [reach(0.01, 0.4), reach(0.03, 0.4), reach(0.01, 1.0)];
        assert!((gripper_deviation(&draws[2], &plan) - 0.6).abs() < 1e-12);
        assert_eq!(gripper_deviation(&draws[2], &[]), 0.0);
        let c = gripper_coherent_chunk(&draws, &plan, 0.2);
        assert!((c[0].dp_m.x - 0.02).abs() < 1e-12 && (c[0].gripper - 0.4).abs() < 1e-12);
        // None within the band, or no plan: all three.
        let opening = [reach(0.01, 1.0), reach(0.01, 0.8)];
        let all = gripper_coherent_chunk(&opening, &plan, 0.2);
        assert!((all[0].gripper - 0.9).abs() < 1e-12, "{:?}", all[0]);
        let all = gripper_coherent_chunk(&draws, &[], 0.2);
        assert!((all[0].gripper - 0.6).abs() < 1e-12, "{:?}", all[0]);
    }

    /// Three draws keep two at half (`⌈3 / 2⌉`), the nearest at none, all at one; one draw
    /// keeps itself.
    #[test]
    fn the_kept_share_is_rounded_up_to_at_least_one_draw() {
        let step = |g: f64| vec![Action::hold(g); 4];
        let start = at_rest();
        let plan = decode(&start, &step(0.4));
        let w = MatchingWeights::default();
        let three = [step(0.4), step(0.5), step(1.0)];
        let c = coherent_chunk(&start, &three, &plan, &w, 0.5);
        assert!((c[0].gripper - 0.45).abs() < 1e-12, "{:?}", c[0]);
        // A share of 0 still keeps the nearest; 1 keeps all.
        let c = coherent_chunk(&start, &three, &plan, &w, 0.0);
        assert!((c[0].gripper - 0.4).abs() < 1e-12, "{:?}", c[0]);
        let c = coherent_chunk(&start, &three, &plan, &w, 1.0);
        assert!((c[0].gripper - 1.9 / 3.0).abs() < 1e-12, "{:?}", c[0]);
        let one = coherent_chunk(&start, &[step(1.0)], &plan, &w, 0.5);
        assert!((one[0].gripper - 1.0).abs() < 1e-12);
    }
}
