//! The paper's entropy policy gradient: the direction each estimator takes from a scored batch.
//!
//! The estimator (eq. 11–12 of the paper):
//! `∇_θj H(Z | Y) = E_y[ H(Z | y) · Σ_t ∇_θj log π_θj(a_t | history_t) ]`,
//! where `y` holds the observations of the frozen, already selected sensors
//! and of candidate `j`, `H(Z | y)` is exact (forward filter), and only `j`
//! is differentiated. [`Estimator::Baseline`] subtracts the leave-one-out
//! batch mean of `H(Z | y)`, which keeps the estimator unbiased and lowers its
//! variance; [`Estimator::Stepwise`] also the entropy before each step.
//!
//! A key design decision is [`Estimator::Counterfactual`], the default: once a
//! policy is nearly deterministic (as after the warm start), the likelihood
//! ratio of the drawn view carries almost no signal about the others, and one
//! batch's gradient is mostly noise. Playing an episode again with each view at
//! one step, on the same robot path and random streams, compares the views
//! directly; the estimate stays unbiased (`tests/estimator_gradient.rs`).
//!
//!
//! Not for the training loop (`crate::training::train`).

use rand::Rng;
use shared::model::Model;
use shared::world::{derive_seed, stream, SeedPurpose};
use shared::ViewAction;

use crate::training::config::{Estimator, TrainConfig};
use crate::training::episodes::Pool;
use crate::training::learner::{Direction, Learner, NativeLearner};
use crate::training::lstm::Lstm;
use crate::training::rollout::{Branch, Record, Rollout};
use crate::training::scorer::Scorer;

/// What an estimator records while scoring a batch, beside the final objectives.
#[derive(Default)]
pub(crate) struct Tracks {
    /// `before[b · T + t]`: the objective of the filter before step `t`'s observations
    /// ([`Estimator::Stepwise`]).
    pub(crate) before: Vec<f64>,
    /// The branches of [`Estimator::Counterfactual`].
    branches: Branches,
}

/// [`Estimator::Counterfactual`]'s episodes played again with another view at one step.
#[derive(Default)]
struct Branches {
    /// Per batch episode, the `K` distinct steps it branches at (`b · K + k`).
    at: Vec<usize>,
    /// Per branch and view (`(b · K + k) · 4 + a`), the final objective with that view at its step.
    outcomes: Vec<f64>,
    rollout: Rollout,
}

impl Branches {
    /// Plays every episode of the batch (pool episodes `first..first + m`, in which model sensor
    /// `sensor` acted as `record` holds, and as `source` holds with network `lstm`) again with each
    /// other view at a step of its own, scores the batch and the branches in one pass (each branch
    /// filtered from its step), records every view's final objective and returns the batch's.
    #[allow(clippy::too_many_arguments)]
    fn play(&mut self, model: &Model, pool: &Pool, first: usize, sensor: usize, lstm: &Lstm, source: &Rollout, record: &Record, scorer: &mut Scorer<'_>, steps_per_episode: usize) -> Vec<f64> {
        let (m, horizon, views) = (record.batch, model.horizon(), ViewAction::COUNT);
        let k = steps_per_episode.min(horizon);
        let id = model.sensors()[sensor].id as u64;
        let seed = derive_seed(pool.seed(), SeedPurpose::Branch, 0);
        self.at.clear();
        let mut order: Vec<usize> = Vec::with_capacity(horizon);
        for b in 0..m {
            // The first k of a partial Fisher–Yates shuffle: k distinct steps, uniformly.
            let mut rng = stream(seed, id, pool.episode_index(first + b));
            order.clear();
            order.extend(0..horizon);
            for i in 0..k {
                let j = rng.random_range(i..horizon);
                order.swap(i, j);
            }
            self.at.extend_from_slice(&order[..k]);
        }
        let mut branches = Vec::with_capacity(m * k * (views - 1));
        for (i, &at) in self.at.iter().enumerate() {
            let b = i / k;
            let taken = record.actions[at * m + b];
            for action in ViewAction::ALL.into_iter().filter(|&a| a != taken) {
                branches.push(Branch { of: b, episode: pool.episode_index(first + b), at, action });
            }
        }
        self.rollout.run_branches(model, lstm, sensor, pool.seed(), source, &branches, |e, t| pool.state(first + branches[e].of, t));
        let episodes: Vec<usize> = (first..first + m).collect();
        let (scored, outcomes) = scorer.score_with_branches(pool, &episodes, &[(sensor, record)], None, &branches, &[(sensor, &self.rollout.record)]);
        let h: Vec<f64> = scored.iter().map(|o| o.entropy_bits).collect();
        self.outcomes.clear();
        self.outcomes.resize(self.at.len() * views, 0.0);
        let mut next = outcomes.iter();
        for (i, &at) in self.at.iter().enumerate() {
            let b = i / k;
            let taken = record.actions[at * m + b];
            for a in ViewAction::ALL {
                self.outcomes[i * views + a.index()] = if a == taken { h[b] } else { next.next().expect("a branch per other view").entropy_bits };
            }
        }
        h
    }
}

/// The [`Direction`] of `estimator` for a batch whose final objectives are `h`:
/// `∂Ĥ/∂ log π(a_t^b | history)` per step and episode, and the exact per-view term if it has one.
pub(crate) fn direction(estimator: Estimator, h: &[f64], tracks: &Tracks, steps: usize) -> Direction {
    let m = h.len();
    let mf = m as f64;
    let loo = |total: f64, x: f64| (total - x) / (mf - 1.0).max(1.0);
    let per_episode = |w: Vec<f64>| Direction::sampled((0..steps).flat_map(|_| w.iter().copied()).collect());
    match estimator {
        Estimator::Paper => per_episode(h.iter().map(|x| x / mf).collect()),
        Estimator::Baseline => {
            let total: f64 = h.iter().sum();
            per_episode(h.iter().map(|&x| (x - loo(total, x)) / mf).collect())
        }
        Estimator::Stepwise => {
            // Advantage of a_t: H_T − H_t, less the other episodes' mean of the same.
            let mut w = vec![0.0; steps * m];
            for t in 0..steps {
                let gain: Vec<f64> = (0..m).map(|b| h[b] - tracks.before[b * steps + t]).collect();
                let total: f64 = gain.iter().sum();
                for b in 0..m {
                    w[t * m + b] = (gain[b] - loo(total, gain[b])) / mf;
                }
            }
            Direction::sampled(w)
        }
        Estimator::Counterfactual => {
            let (views, branches) = (ViewAction::COUNT, &tracks.branches);
            let k = branches.at.len() / m.max(1);
            // Each step is among an episode's k with probability k / T.
            let scale = steps as f64 / k.max(1) as f64 / mf;
            let mut direction = Direction { sampled: vec![0.0; steps * m], views: vec![0.0; steps * m * views] };
            for (i, &tau) in branches.at.iter().enumerate() {
                let b = i / k;
                // The views' mean is subtracted only for rounding: Σ_a ∇π(a) is zero.
                let q = &branches.outcomes[i * views..(i + 1) * views];
                let mean = q.iter().sum::<f64>() / views as f64;
                for (a, &value) in q.iter().enumerate() {
                    direction.views[(tau * m + b) * views + a] = scale * (value - mean);
                }
            }
            direction
        }
    }
}

/// The estimate of `∇ E[H(· | Y)]` with respect to `lstm`'s parameters that
/// `config.estimator` makes from pool episodes `first..first + config.samples`
/// (the candidate at model position `sensor` beside the pool's frozen sensors),
/// without a step: what an iteration descends along, for checking.
pub fn estimated_gradient(model: &Model, pool: &Pool, sensor: usize, config: &TrainConfig, lstm: &Lstm, first: usize) -> Vec<f32> {
    let m = config.samples;
    let mut learner = NativeLearner::new(lstm.clone(), config.learning_rate);
    learner.act(model, sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &|b, t| pool.state(first + b, t));
    let (mut scorer, mut tracks) = (Scorer::new(model, config.objective), Tracks::default());
    let direction = estimate(config, model, pool, first, sensor, &learner, &mut scorer, &mut tracks).1;
    learner.gradient(&direction).to_vec()
}

/// Scores batch episodes `first..first + M` of `pool`, in which the candidate at model position
/// `sensor` acted through `learner` beside the pooled sensors, and makes the direction of `config`'s
/// estimator: the final objectives and the direction.
#[allow(clippy::too_many_arguments)]
pub(crate) fn estimate(config: &TrainConfig, model: &Model, pool: &Pool, first: usize, sensor: usize, learner: &dyn Learner, scorer: &mut Scorer<'_>, tracks: &mut Tracks) -> (Vec<f64>, Direction) {
    let (estimator, record) = (config.estimator, learner.record());
    let h = if estimator == Estimator::Counterfactual {
        // The branches start from the network's states in the batch: the learner's own when it keeps
        // them natively, else a replay of its record by its network.
        let (owned_lstm, mut owned_rollout);
        let (lstm, source) = match learner.native_rollout() {
            Some(native) => native,
            None => {
                owned_lstm = learner.network();
                owned_rollout = Rollout::default();
                owned_rollout.replay(&owned_lstm, record);
                (&owned_lstm, &owned_rollout)
            }
        };
        tracks.before.clear();
        tracks.branches.play(model, pool, first, sensor, lstm, source, record, scorer, config.branch_steps)
    } else {
        score_batch(estimator, pool, first, record.batch, &[(sensor, record)], scorer, &mut tracks.before)
    };
    let direction = direction(estimator, &h, tracks, model.horizon());
    (h, direction)
}

/// Scores batch episodes `first..first + m` of `pool` with `extra` beside the
/// pooled sensors: the final objectives, and the objectives before each step
/// when `estimator` needs them.
pub(crate) fn score_batch(estimator: Estimator, pool: &Pool, first: usize, m: usize, extra: &[(usize, &Record)], scorer: &mut Scorer<'_>, before: &mut Vec<f64>) -> Vec<f64> {
    before.clear();
    let track = estimator == Estimator::Stepwise;
    scorer.score(pool, first, m, extra, track.then_some(before)).iter().map(|o| o.entropy_bits).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::train::median;

    #[test]
    fn estimator_weights() {
        let h = [0.2, 0.4, 0.9];
        let weights = |estimator, before: &[f64]| direction(estimator, &h, &Tracks { before: before.to_vec(), branches: Branches::default() }, 2).sampled;
        let p = weights(Estimator::Paper, &[]);
        // Every step of an episode has its weight.
        assert!((p[2] - 0.3).abs() < 1e-12 && (p[5] - 0.3).abs() < 1e-12);
        let b = weights(Estimator::Baseline, &[]);
        // Leave-one-out: (0.9 − (0.2 + 0.4)/2) / 3.
        assert!((b[2] - 0.2).abs() < 1e-12 && (b[5] - 0.2).abs() < 1e-12);
        // Stepwise, step 1 with entropies before it 0.5, 0.5, 0.3: gains −0.3, −0.1, 0.6;
        // episode 2: (0.6 − (−0.3 − 0.1)/2) / 3.
        let s = weights(Estimator::Stepwise, &[0.0, 0.5, 0.0, 0.5, 0.0, 0.3]);
        assert!((s[3 + 2] - 0.8 / 3.0).abs() < 1e-12, "{s:?}");
        // Step 0 (constant before it) is the leave-one-out baseline of the final entropies.
        assert!((s[2] - 0.2).abs() < 1e-12);
        // Counterfactual: episode 2 branched at step 1 with views' outcomes 0.9, 0.5, 0.7, 0.9 (mean 0.75):
        // weights T · (q − mean) / M at (step 1, episode 2) only.
        let mut branches = Branches { at: vec![0, 0, 1], outcomes: vec![0.0; 12], ..Branches::default() };
        branches.outcomes[8..].copy_from_slice(&[0.9, 0.5, 0.7, 0.9]);
        let c = direction(Estimator::Counterfactual, &h, &Tracks { before: Vec::new(), branches }, 2);
        assert!(c.sampled.iter().all(|&w| w == 0.0));
        assert!((c.views[(3 + 2) * 4 + 1] - 2.0 * (0.5 - 0.75) / 3.0).abs() < 1e-12, "{:?}", c.views);
        assert!(c.views[..(3 + 2) * 4].iter().all(|&w| w == 0.0));
        assert!((median(&mut [3.0, 1.0, 2.0]) - 2.0).abs() < 1e-12);
    }
}
