//! The robot's policy: its moves, the expected steps to a goal from every free cell by value
//! iteration, and the chain towards the goal that the scenario's robot policy makes of them.
//!
//! Not for: the grid's geometry (the outcomes of the moves are `compile`'s) or the chain's storage.

use std::vec::Vec;
use std::vec;

use crate::scenario::RobotPolicy;

/// The robot's moves, in the order the value iteration considers them.
pub(super) const MOVES: [(i64, i64); 5] = [(0, -1), (0, 1), (1, 0), (-1, 0), (0, 0)];

/// The robot's chain towards free cell `goal`, per free cell its successors (ascending) and their
/// probabilities: each move weighed by `policy` on its expected steps to the goal
/// ([`shortest_path_values`]); the goal, and a cell that cannot reach it, keep the robot where it is.
pub(super) fn robot_chain(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize, policy: &RobotPolicy) -> Vec<Vec<(u32, f64)>> {
    let values = shortest_path_values(outcomes, goal);
    let mut chain = Vec::with_capacity(outcomes.len());
    for f in 0..outcomes.len() {
        if f == goal || !values[f].is_finite() {
            chain.push(vec![(f as u32, 1.0)]);
            continue;
        }
        let q: Vec<f64> = outcomes[f]
            .iter()
            .map(|o| 1.0 + o.iter().map(|&(to, p)| p * values[to as usize]).sum::<f64>())
            .collect();
        let q_min = q.iter().cloned().fold(f64::INFINITY, f64::min);
        let weights: Vec<f64> = q
            .iter()
            .map(|&qa| match *policy {
                RobotPolicy::Softmax { temperature } => (-(qa - q_min) / temperature).exp(),
                RobotPolicy::Argmax => {
                    if qa <= q_min + 1e-9 { 1.0 } else { 0.0 }
                }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        let mut next: Vec<(u32, f64)> = Vec::new();
        for (m, w) in weights.iter().enumerate() {
            for &(to, p) in &outcomes[f][m] {
                let p = p * w / total;
                if p <= 0.0 {
                    continue;
                }
                match next.iter_mut().find(|(t, _)| *t == to) {
                    Some(e) => e.1 += p,
                    None => next.push((to, p)),
                }
            }
        }
        next.sort_by_key(|e| e.0);
        chain.push(next);
    }
    chain
}

/// Expected number of steps to `goal` under the best policy, per free cell
/// (infinite where the goal cannot be reached), by Gauss–Seidel value iteration.
fn shortest_path_values(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize) -> Vec<f64> {
    let n = outcomes.len();
    // Cells that can reach the goal: a search backwards over positive-probability moves to other cells.
    let mut into: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (f, moves) in outcomes.iter().enumerate() {
        for &(t, p) in moves.iter().flatten() {
            if p > 0.0 && t as usize != f {
                into[t as usize].push(f as u32);
            }
        }
    }
    let mut reaches = vec![false; n];
    reaches[goal] = true;
    let mut frontier = vec![goal as u32];
    while let Some(t) = frontier.pop() {
        for &f in &into[t as usize] {
            if !reaches[f as usize] {
                reaches[f as usize] = true;
                frontier.push(f);
            }
        }
    }
    // Per cell, the moves that may leave it: the probability of staying, and the other outcomes in
    // their order, so that each sweep adds the same products in the same order.
    let mut move_start = vec![0u32];
    let (mut stays, mut outcome_start, mut others) = (Vec::new(), vec![0u32], Vec::new());
    for (f, moves) in outcomes.iter().enumerate() {
        for o in moves {
            let stay: f64 = o.iter().filter(|e| e.0 as usize == f).map(|e| e.1).sum();
            if stay >= 1.0 {
                continue;
            }
            stays.push(stay);
            others.extend(o.iter().filter(|e| e.0 as usize != f).copied());
            outcome_start.push(others.len() as u32);
        }
        move_start.push(stays.len() as u32);
    }
    let mut v: Vec<f64> = (0..n).map(|f| if reaches[f] { 0.0 } else { f64::INFINITY }).collect();
    for _ in 0..1_000_000 {
        let mut delta: f64 = 0.0;
        for f in 0..n {
            if f == goal || !reaches[f] {
                continue;
            }
            let mut best = f64::INFINITY;
            for m in move_start[f] as usize..move_start[f + 1] as usize {
                // Solve v = 1 + stay·v + Σ_{t≠f} p·v(t) for v: exact for self-loops.
                let rest: f64 = others[outcome_start[m] as usize..outcome_start[m + 1] as usize].iter().map(|&(t, p)| p * v[t as usize]).sum();
                best = best.min((1.0 + rest) / (1.0 - stays[m]));
            }
            delta = delta.max((best - v[f]).abs());
            v[f] = best;
        }
        if delta < 1e-12 {
            break;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value iteration as plainly written: the same sweeps over the moves as they are given.
    fn plain_shortest_path_values(outcomes: &[Vec<Vec<(u32, f64)>>], goal: usize) -> Vec<f64> {
        let n = outcomes.len();
        let mut reaches = vec![false; n];
        reaches[goal] = true;
        let mut changed = true;
        while changed {
            changed = false;
            for f in 0..n {
                if !reaches[f] && outcomes[f].iter().any(|o| o.iter().any(|&(t, p)| p > 0.0 && reaches[t as usize] && t as usize != f)) {
                    reaches[f] = true;
                    changed = true;
                }
            }
        }
        let mut v: Vec<f64> = (0..n).map(|f| if reaches[f] { 0.0 } else { f64::INFINITY }).collect();
        for _ in 0..1_000_000 {
            let mut delta: f64 = 0.0;
            for f in (0..n).filter(|&f| f != goal && reaches[f]) {
                let best = outcomes[f]
                    .iter()
                    .filter_map(|o| {
                        let stay: f64 = o.iter().filter(|e| e.0 as usize == f).map(|e| e.1).sum();
                        let rest: f64 = o.iter().filter(|e| e.0 as usize != f).map(|e| e.1 * v[e.0 as usize]).sum();
                        (stay < 1.0).then(|| (1.0 + rest) / (1.0 - stay))
                    })
                    .fold(f64::INFINITY, f64::min);
                delta = delta.max((best - v[f]).abs());
                v[f] = best;
            }
            if delta < 1e-12 {
                break;
            }
        }
        v
    }

    #[test]
    fn value_iteration_equals_the_plain_sweeps_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..40 {
            let n = rng.random_range(2..40);
            // Random moves over random cells, some staying for sure, some never leaving a dead end.
            let outcomes: Vec<Vec<Vec<(u32, f64)>>> = (0..n)
                .map(|f| {
                    (0..rng.random_range(1..5))
                        .map(|_| {
                            if rng.random::<f64>() < 0.1 {
                                return vec![(f as u32, 1.0)];
                            }
                            let k = rng.random_range(1..4);
                            let w: Vec<f64> = (0..k).map(|_| rng.random::<f64>()).collect();
                            let total: f64 = w.iter().sum();
                            w.iter().map(|x| (rng.random_range(0..n) as u32, x / total)).collect()
                        })
                        .collect()
                })
                .collect();
            let goal = rng.random_range(0..n);
            let (fast, plain) = (shortest_path_values(&outcomes, goal), plain_shortest_path_values(&outcomes, goal));
            assert_eq!(fast.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), plain.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        }
    }
}
