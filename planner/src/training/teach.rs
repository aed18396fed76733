//! The teachers a warm start imitates, acting in batches of episodes: any [`SensingPolicy`]
//! ([`teach`]), the batched myopic policy on a sensor's own history ([`teach_myopic`]) and on the
//! team's belief ([`teach_on_team_belief`]).
//!
//! Not for the imitation itself (`crate::training::warm_start`).

use std::ops::Range;

use shared::batch_filter::{BatchFilter, LANES};
use shared::filter::SensorObservation;
use shared::model::Model;
use shared::world::Objective;

use crate::policy::{smooth, SensingPolicy};
use crate::training::episodes::Pool;
use crate::training::lstm::ACTIONS;
use crate::training::rollout::{Draws, Record};

/// `teacher` acting as sensor position `sensor` in `episodes` of `seed`,
/// the robot being in `state(b, t)`: its actions drawn through [`Draws`],
/// so exactly as the world loop would draw them.
pub fn teach(model: &Model, teacher: &dyn SensingPolicy, sensor: usize, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) -> Record {
    let b = (episodes.end - episodes.start) as usize;
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, seed, episodes, &mut record);
    let mut memories: Vec<Vec<f32>> = (0..b).map(|_| vec![0.0; teacher.memory_len()]).collect();
    memories.iter_mut().for_each(|m| teacher.reset(m));
    let mut probs = vec![0.0f32; b * ACTIONS];
    for t in 0..model.horizon() {
        for (k, m) in memories.iter().enumerate() {
            let p = teacher.action_probabilities(m);
            for a in 0..ACTIONS {
                probs[k * ACTIONS + a] = p[a] as f32;
            }
        }
        draws.step(model, t, &probs, &state, &mut record);
        for (k, m) in memories.iter_mut().enumerate() {
            let i = t * b + k;
            teacher.observe(m, record.actions[i], record.observations[i]);
        }
    }
    record
}

/// Expected entropies (bits) closer than this to the least are ties for [`teach_myopic`]: far above the
/// rounding of a sum of a few hundred terms, far below any gain a view could show.
const TIE_BITS: f64 = 1e-12;

/// [`teach`] with the myopic policy of sensor position `sensor` (smoothed by `smoothing`, as
/// [`crate::policy::Smoothed`]) as the teacher, its beliefs kept for all episodes side by side in
/// [`BatchFilter`]s instead of one belief per episode.
///
/// A key design decision: the policy needs the predicted belief only at the cells its four views cover,
/// and per type its total (the posterior's: a prediction keeps each type's mass), so each step reads
/// those few states' predictions off the filter ([`BatchFilter::predicted_mass`]) and the filter's one
/// sweep per step serves every episode. The per-episode policy converts, updates and predicts a whole
/// belief per episode and step; at a 100×100 site this takes the warm start's wall time down about
/// five times (BENCHMARKS.md).
///
/// The beliefs are `f64` where [`Myopic`](crate::policy::myopic::Myopic)'s memory is `f32`: the views are the
/// same but where two views' expected entropies lie within rounding of each other (a test holds every
/// choice to the least expected entropy of a dense `f64` filter of the sensor's history). Among views
/// tied within `TIE_BITS` it draws evenly, where the per-episode policy breaks ties by its rounding.
pub fn teach_myopic(model: &Model, sensor: usize, objective: Objective, smoothing: f64, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) -> Record {
    let b = (episodes.end - episodes.start) as usize;
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, seed, episodes, &mut record);
    let myopic = crate::policy::myopic::Myopic::for_objective(model, sensor, objective);
    let (nf, nt) = (model.free_cell_count(), model.type_count());
    // The free cells some view covers, and where each view's cells are among them.
    let views = myopic.view_free_cells();
    let mut covered: Vec<usize> = views.iter().flatten().copied().collect();
    covered.sort_unstable();
    covered.dedup();
    let positions = views.each_ref().map(|cells| cells.iter().map(|f| covered.binary_search(f).expect("covered")).collect::<Vec<usize>>());
    let mut filters: Vec<BatchFilter> = (0..b).step_by(LANES).map(|first| BatchFilter::new(model, LANES.min(b - first))).collect();
    // Per filter, type-major then covered cell, lane innermost.
    let mut masses = vec![0.0; nt * covered.len() * LANES];
    let mut probs = vec![0.0f32; b * ACTIONS];
    let mut observations = Vec::with_capacity(LANES);
    for t in 0..model.horizon() {
        for (c, filter) in filters.iter_mut().enumerate() {
            let lanes = filter.lanes();
            for z in 0..nt {
                for (k, &f) in covered.iter().enumerate() {
                    filter.predicted_mass(z * nf + f, &mut masses[(z * covered.len() + k) * lanes..][..lanes]);
                }
            }
            let posteriors = filter.type_posteriors();
            for lane in 0..lanes {
                let expected = myopic.expected_per_view_from(&posteriors[lane * nt..(lane + 1) * nt], |a, z, i| masses[(z * covered.len() + positions[a][i]) * lanes + lane]);
                // Views within rounding of the least are ties, and the teacher is indifferent among them:
                // its probability is spread over them evenly. (Where no view holds any of the belief all
                // four tie; the per-episode policy breaks such ties by its rounding, in effect at random,
                // and a student copying one fixed view there learned a worse policy.)
                let least = expected.iter().copied().fold(f64::INFINITY, f64::min);
                let tied = expected.map(|h| h <= least + TIE_BITS);
                let share = 1.0 / tied.iter().filter(|&&t| t).count() as f64;
                let k = c * LANES + lane;
                let smoothed = smooth(tied.map(|t| if t { share } else { 0.0 }), smoothing);
                for (p, s) in probs[k * ACTIONS..(k + 1) * ACTIONS].iter_mut().zip(smoothed) {
                    *p = s as f32;
                }
            }
        }
        draws.step(model, t, &probs, &state, &mut record);
        for (c, filter) in filters.iter_mut().enumerate() {
            observations.clear();
            observations.extend((0..filter.lanes()).map(|lane| {
                let i = t * b + c * LANES + lane;
                (lane, SensorObservation { sensor, action: record.actions[i], observation: record.observations[i] })
            }));
            filter.step(&observations).expect("a model's own record is possible");
        }
    }
    record
}

/// The myopic policy of sensor position `sensor` on the team's belief, acting in pool episodes
/// `first..first + m`: at each step it takes the view of least expected `H(Z)` given everything it and
/// the pool's sensors saw before that step, with a share `smoothing` of its probability spread evenly
/// over the views (as [`crate::policy::Smoothed`]). Its actions are drawn through [`Draws`] as
/// [`teach`]'s are.
///
/// A sensor cannot follow it, since it does not see the others' records; imitated from the sensor's own
/// history, it teaches the sensor where the frozen sensors tend to look already.
pub fn teach_on_team_belief(model: &Model, sensor: usize, objective: Objective, smoothing: f64, pool: &Pool, first: usize, m: usize) -> Record {
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &mut record);
    let myopic = crate::policy::myopic::Myopic::for_objective(model, sensor, objective);
    let mut beliefs: Vec<Vec<f64>> = (0..m).map(|_| model.initial().to_vec()).collect();
    let mut probs = vec![0.0f32; m * ACTIONS];
    for t in 0..model.horizon() {
        for (k, belief) in beliefs.iter().enumerate() {
            let best = myopic.best_view(belief).index();
            let smoothed = smooth(std::array::from_fn(|a| if a == best { 1.0 } else { 0.0 }), smoothing);
            for (p, s) in probs[k * ACTIONS..(k + 1) * ACTIONS].iter_mut().zip(smoothed) {
                *p = s as f32;
            }
        }
        draws.step(model, t, &probs, |b, t| pool.state(first + b, t), &mut record);
        for (k, belief) in beliefs.iter_mut().enumerate() {
            let i = t * m + k;
            let own = SensorObservation { sensor, action: record.actions[i], observation: record.observations[i] };
            let mut seen = vec![own];
            pool.step_observations(first + k, &[], k, t, |o| seen.push(o));
            crate::policy::myopic::Myopic::fold(model, belief, seen);
        }
    }
    record
}
