//! Scoring episodes of a [`Pool`] with records beside its frozen sensors: the batch estimates
//! training descends on ([`Scorer`]) and the outcomes candidates are compared by
//! ([`evaluate_on_pool`], [`myopic_on_pool`]).
//!
//! Not for the Monte-Carlo estimate of a team of policies (`crate::evaluation`), which plays
//! episodes through the world loop.

use std::ops::Range;

use rayon::prelude::*;
use shared::batch_filter::{BatchFilter, LANES};
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::{Objective, Outcome};

use crate::training::episodes::{Pool, CHUNK};
use crate::training::lstm::Lstm;
use crate::training::rollout::{Branch, Record, Rollout};
use crate::training::teach::teach_myopic;

/// The most memory one scorer's filter takes to hold branches beside their sources (`states · lanes`
/// numbers): 256 MiB, which holds a 200×200 site's (81,426 states) 100 episodes and their 300
/// branches of the counterfactual estimator in one filter.
const BRANCH_FILTER_BYTES: usize = 256 << 20;

/// Scores pool episodes: filters each with the pooled sensors' records and `extra` ones, and gives its
/// outcome (and, when asked, the objective before each step).
///
/// The type objective goes through [`BatchFilter`], up to [`LANES`] episodes per pass; the
/// trajectory objective through one [`ForwardFilter`] per episode. Both give every episode exactly the
/// numbers a single filter gives it alone.
pub struct Scorer<'m> {
    model: &'m Model,
    objective: Objective,
    single: ForwardFilter<'m>,
    batch: Option<BatchFilter<'m>>,
    step: Vec<SensorObservation>,
    lane_step: Vec<(usize, SensorObservation)>,
    entropies: Vec<f64>,
    map_types: Vec<usize>,
}

impl<'m> Scorer<'m> {
    /// A scorer of `objective` on `model`.
    pub fn new(model: &'m Model, objective: Objective) -> Self {
        Scorer { model, objective, single: objective.filter(model), batch: None, step: Vec::new(), lane_step: Vec::new(), entropies: Vec::new(), map_types: Vec::new() }
    }

    /// Outcomes of pool episodes `first..first + m`, which `extra`'s records (sensor position, record)
    /// hold as their batch episodes `0..m`. With `before`, also pushes, episode after episode, the
    /// objective of the filter before each step's observations: `0` before step 0 (any constant serves:
    /// it is a baseline, and the batch term cancels it), then after steps `0..t−1`.
    ///
    /// # Panics
    /// If a pooled or extra observation is impossible under the model (they are sampled from it).
    pub fn score(&mut self, pool: &Pool, first: usize, m: usize, extra: &[(usize, &Record)], before: Option<&mut Vec<f64>>) -> Vec<Outcome> {
        let episodes: Vec<usize> = (first..first + m).collect();
        self.score_episodes(pool, &episodes, extra, before)
    }

    /// [`score`](Self::score) of any pool episodes: batch episode `b` of `extra`'s records is pool
    /// episode `episodes[b]`.
    ///
    /// # Panics
    /// As [`score`](Self::score).
    pub fn score_episodes(&mut self, pool: &Pool, episodes: &[usize], extra: &[(usize, &Record)], before: Option<&mut Vec<f64>>) -> Vec<Outcome> {
        self.score_with_branches(pool, episodes, extra, before, &[], &[]).0
    }

    /// [`score_episodes`](Self::score_episodes), and the outcomes of `branches` of those episodes
    /// (branch `j` of batch episode `branches[j].of`, with `own`'s records as its batch episode `j`, which
    /// equal its source's before its step). Each branch is filtered from its step on, from its source's
    /// belief there ([`BatchFilter::fork`]): the numbers of filtering it from step 0, bit for bit, for
    /// the steps before its own.
    ///
    /// # Panics
    /// As [`score`](Self::score); if a branch's source is not a batch episode or its step is past the
    /// horizon.
    pub fn score_with_branches(&mut self, pool: &Pool, episodes: &[usize], extra: &[(usize, &Record)], mut before: Option<&mut Vec<f64>>, branches: &[Branch], own: &[(usize, &Record)]) -> (Vec<Outcome>, Vec<Outcome>) {
        let m = episodes.len();
        let (model, horizon) = (self.model, self.model.horizon());
        assert!(branches.iter().all(|b| b.of < m && b.at < horizon), "a branch outside the batch's {m} episodes of {horizon} steps");
        match self.objective {
            Objective::Trajectory => {
                let scored = (0..m).map(|b| self.score_one(pool, episodes[b], extra, b, before.as_deref_mut())).collect();
                let branched = branches.iter().enumerate().map(|(j, branch)| self.score_one(pool, episodes[branch.of], own, j, None)).collect();
                return (scored, branched);
            }
            // Below: the type objective's batched filter.
            Objective::Type => {}
        }
        // As few passes as LANES allows, their lanes evened out and rounded up to whole vectors.
        let lanes = m.div_ceil(m.div_ceil(LANES).max(1)).max(1).next_multiple_of(4).min(LANES);
        // A pass's branches share its filter: every state's bookkeeping, and the reads of its rows,
        // serve the branches with their sources. As many as fit in BRANCH_FILTER_BYTES (or as many as
        // the pass's own episodes), else in several filters, each filtering the pass's episodes again.
        let fit = (BRANCH_FILTER_BYTES / (model.state_count() * 8).max(1)).max(LANES);
        let mut outcomes = Vec::with_capacity(m);
        let mut branched: Vec<Option<Outcome>> = vec![None; branches.len()];
        let base = before.as_ref().map_or(0, |b| b.len());
        if let Some(before) = before.as_deref_mut() {
            before.resize(base + m * horizon, 0.0);
        }
        for start in (0..m).step_by(lanes) {
            let count = lanes.min(m - start);
            // Lane `count + i` of group `g` is branch `groups[g][i]`, forked at its step: in step order.
            let mut mine: Vec<usize> = (0..branches.len()).filter(|&j| (start..start + count).contains(&branches[j].of)).collect();
            mine.sort_by_key(|&j| branches[j].at);
            let room = fit.saturating_sub(count).max(count).max(1);
            let groups: Vec<&[usize]> = if mine.is_empty() { vec![&mine[..]] } else { mine.chunks(room).collect() };
            for (g, group) in groups.iter().enumerate() {
                let need = (count + group.len()).next_multiple_of(4).max(lanes);
                if self.batch.as_ref().is_none_or(|f| f.lanes() != need) {
                    self.batch = Some(BatchFilter::new(model, need));
                }
                let filter = self.batch.as_mut().expect("made above");
                filter.reset_with(count);
                for t in 0..horizon {
                    while let Some(&j) = group.get(filter.active_lanes() - count).filter(|&&j| branches[j].at == t) {
                        filter.fork(branches[j].of - start);
                    }
                    if t > 0 && g == 0 {
                        if let Some(before) = before.as_deref_mut() {
                            filter.type_entropies_bits(&mut self.entropies);
                            for (k, &h) in self.entropies[..count].iter().enumerate() {
                                before[base + (start + k) * horizon + t] = h;
                            }
                        }
                    }
                    self.lane_step.clear();
                    for k in 0..count {
                        let lane_step = &mut self.lane_step;
                        pool.step_observations(episodes[start + k], extra, start + k, t, |o| lane_step.push((k, o)));
                    }
                    for (i, &j) in group[..filter.active_lanes() - count].iter().enumerate() {
                        let lane_step = &mut self.lane_step;
                        pool.step_observations(episodes[branches[j].of], own, j, t, |o| lane_step.push((count + i, o)));
                    }
                    filter.step(&self.lane_step).unwrap_or_else(|(lane, e)| match lane.checked_sub(count) {
                        None => panic!("episode {}: sampled observations impossible under the model: {e}", episodes[start + lane]),
                        Some(i) => panic!("branch {}: sampled observations impossible under the model: {e}", group[i]),
                    });
                }
                filter.type_entropies_bits(&mut self.entropies);
                filter.map_types(&mut self.map_types);
                let outcome = |lane: usize, e: usize| Outcome { entropy_bits: self.entropies[lane], true_type: model.state_type(pool.state(e, 0)), map_type: self.map_types[lane] };
                if g == 0 {
                    outcomes.extend((0..count).map(|k| outcome(k, episodes[start + k])));
                }
                for (i, &j) in group.iter().enumerate() {
                    branched[j] = Some(outcome(count + i, episodes[branches[j].of]));
                }
            }
        }
        (outcomes, branched.into_iter().map(|o| o.expect("every branch scored")).collect())
    }

    /// Frees the batched filter's beliefs; the next [`score`](Self::score) allocates them again.
    pub fn release_buffers(&mut self) {
        self.batch = None;
    }

    /// Pool episode `e` alone, batch episode `b` of `extra`'s records.
    fn score_one(&mut self, pool: &Pool, e: usize, extra: &[(usize, &Record)], b: usize, mut before: Option<&mut Vec<f64>>) -> Outcome {
        let (model, objective, filter, step) = (self.model, self.objective, &mut self.single, &mut self.step);
        filter.reset();
        for t in 0..model.horizon() {
            if let Some(before) = before.as_deref_mut() {
                before.push(if t == 0 { 0.0 } else { objective.entropy_bits(filter) });
            }
            step.clear();
            pool.step_observations(e, extra, b, t, |o| step.push(o));
            filter.step(step).expect("sampled observations are possible under the model");
        }
        Outcome { entropy_bits: objective.entropy_bits(filter), true_type: model.state_type(pool.state(e, 0)), map_type: filter.map_type() }
    }
}

/// Outcomes of every pool episode with `extra` LSTMs acting beside the pooled sensors.
pub fn evaluate_on_pool(model: &Model, objective: Objective, pool: &Pool, extra: &[(usize, &Lstm)]) -> Vec<Outcome> {
    score_pool_chunks(model, objective, pool, |start, episodes| {
        extra
            .iter()
            .map(|&(sensor, lstm)| {
                let mut r = Rollout::default();
                r.run(model, lstm, sensor, pool.seed(), episodes.clone(), |b, t| pool.state(start + b, t));
                (sensor, r.record)
            })
            .collect()
    })
}

/// Outcomes of every pool episode with the unsmoothed myopic policy of sensor position `sensor` acting
/// beside the pooled sensors ([`teach_myopic`]'s batched policy, on the sensor's own history), as
/// [`evaluate_on_pool`] scores an LSTM there: the same episodes, so the two pair.
pub fn myopic_on_pool(model: &Model, objective: Objective, pool: &Pool, sensor: usize) -> Vec<Outcome> {
    score_pool_chunks(model, objective, pool, |start, episodes| vec![(sensor, teach_myopic(model, sensor, objective, 0.0, pool.seed(), episodes, |b, t| pool.state(start + b, t)))])
}

/// The pool's episodes scored in chunks of [`CHUNK`] in parallel, each beside the records `act(start,
/// episodes)` makes for the chunk's pool episodes `start..` (the seed's episode indices `episodes`):
/// the chunks do not depend on the threads, so neither do the outcomes.
fn score_pool_chunks(model: &Model, objective: Objective, pool: &Pool, act: impl Fn(usize, Range<u64>) -> Vec<(usize, Record)> + Sync) -> Vec<Outcome> {
    let chunks: Vec<Vec<Outcome>> = (0..pool.len().div_ceil(CHUNK))
        .into_par_iter()
        .map_init(|| Scorer::new(model, objective), |scorer, c| {
            let start = c * CHUNK;
            let len = CHUNK.min(pool.len() - start);
            let records = act(start, pool.episode_index(start)..pool.episode_index(start + len));
            let with: Vec<(usize, &Record)> = records.iter().map(|(sensor, r)| (*sensor, r)).collect();
            scorer.score(pool, start, len, &with, None)
        })
        .collect();
    chunks.into_iter().flatten().collect()
}
