//! Training LSTM sensing policies with the paper's entropy policy gradient: one candidate beside
//! frozen sensors ([`CandidateTrainer`], [`train_from`]), or a set at once against their joint
//! objective (the independent policy gradient, [`train_independent`]).
//!
//! The pieces it runs: the episodes ([`crate::training::episodes`]), the batches acted and scored
//! ([`crate::training::rollout`], [`crate::training::scorer`]), the estimators
//! ([`crate::training::estimators`]), the warm start ([`crate::training::warm_start`]) and the
//! learner of each backend ([`crate::training::learner`]).

use std::time::Instant;

use shared::model::Model;

use crate::training::config::{learner, Estimator, TrainConfig};
use crate::training::episodes::Episodes;
use crate::training::estimators::{direction, estimate, score_batch, Tracks};
use crate::training::learner::Learner;
use crate::training::lstm::Lstm;
use crate::training::rollout::Record;
use crate::training::scorer::Scorer;
use crate::training::warm_start::starting_network;

/// A trained policy and its training record.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The network.
    pub lstm: Lstm,
    /// The batch estimate of the objective at every iteration (before its update), bits.
    pub curve: Vec<f64>,
    /// Median wall time of one iteration, milliseconds.
    pub ms_per_iteration: f64,
}

impl Trained {
    /// Mean batch estimate over the last 10 % of the iterations (at least one), bits.
    pub fn final_training_entropy_bits(&self) -> f64 {
        let tail = (self.curve.len() / 10).max(1);
        self.curve[self.curve.len().saturating_sub(tail)..].iter().sum::<f64>() / tail as f64
    }
}

/// One candidate's training state: its learner and reusable buffers.
pub struct CandidateTrainer<'a> {
    model: &'a Model,
    episodes: &'a Episodes<'a>,
    sensor: usize,
    config: TrainConfig,
    learner: Box<dyn Learner + Send>,
    scorer: Scorer<'a>,
    tracks: Tracks,
}

impl<'a> CandidateTrainer<'a> {
    /// A fresh network for the candidate at model position `sensor`, beside the episodes' frozen sensors.
    ///
    /// # Panics
    /// As [`learner`].
    pub fn new(model: &'a Model, episodes: &'a Episodes<'a>, sensor: usize, config: &TrainConfig, init_seed: u64) -> Self {
        Self::from_network(model, episodes, sensor, config, starting_network(model, config, sensor, init_seed))
    }

    /// Training of `lstm` as the candidate at model position `sensor`, beside the episodes' frozen sensors.
    ///
    /// # Panics
    /// As [`learner`].
    pub fn from_network(model: &'a Model, episodes: &'a Episodes<'a>, sensor: usize, config: &TrainConfig, lstm: Lstm) -> Self {
        let learner = learner(lstm, config, config.learning_rate);
        CandidateTrainer { model, episodes, sensor, config: *config, learner, scorer: Scorer::new(model, config.objective), tracks: Tracks::default() }
    }

    /// Iteration `it`: samples episodes `it·M … (it+1)·M − 1` with the
    /// current policy, estimates the gradient and takes one Adam step.
    /// Returns the batch estimate of the objective, bits.
    ///
    /// # Panics
    /// If there are not that many episodes.
    pub fn iteration(&mut self, it: usize) -> f64 {
        let (model, m) = (self.model, self.config.samples);
        let batch = self.episodes.batch(it * m, m);
        let (pool, first) = (&*batch, batch.first);
        self.learner.act(model, self.sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &|b, t| pool.state(first + b, t));
        let (h, direction) = estimate(&self.config, model, pool, first, self.sensor, &*self.learner, &mut self.scorer, &mut self.tracks);
        self.learner.descend(&direction);
        h.iter().sum::<f64>() / m as f64
    }

    /// The network as trained so far.
    pub fn network(&self) -> Lstm {
        self.learner.network()
    }

    /// Frees the buffers only an iteration needs (a batch filter's beliefs, `states × 64 × 16` bytes,
    /// and the learner's forward trace, `T × M × hidden × 24` bytes or so) until the next iteration, for a
    /// trainer that waits while others train.
    pub fn release_buffers(&mut self) {
        self.scorer.release_buffers();
        self.tracks = Tracks::default();
        self.learner.release_buffers();
    }

    /// The optimiser's state (`None` for a backend that cannot hand it over): with [`network`](Self::network),
    /// what [`restore_optimiser`](Self::restore_optimiser) needs to go on elsewhere exactly as here.
    pub fn optimiser_state(&self) -> Option<crate::training::adam::AdamState> {
        self.learner.optimiser_state()
    }

    /// Goes on from `state`, taken from a trainer of the same candidate whose network this one was made from.
    pub fn restore_optimiser(&mut self, state: crate::training::adam::AdamState) -> Result<(), String> {
        self.learner.restore_optimiser(state)
    }
}

/// Trains the candidate at model position `sensor` beside the episodes' frozen
/// sensors for `config.iterations` iterations; there must be
/// `iterations · samples` episodes. Calls `progress` after every iteration.
pub fn train_candidate(model: &Model, episodes: &Episodes<'_>, sensor: usize, config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Trained {
    train_from(model, episodes, sensor, config, starting_network(model, config, sensor, init_seed), progress)
}

/// [`train_candidate`] from the given network instead of a fresh one.
pub fn train_from(model: &Model, episodes: &Episodes<'_>, sensor: usize, config: &TrainConfig, lstm: Lstm, progress: &(dyn Fn() + Sync)) -> Trained {
    let mut trainer = CandidateTrainer::from_network(model, episodes, sensor, config, lstm);
    let mut curve = Vec::with_capacity(config.iterations);
    let mut times = Vec::with_capacity(config.iterations);
    for it in 0..config.iterations {
        let started = Instant::now();
        curve.push(trainer.iteration(it));
        times.push(started.elapsed().as_secs_f64() * 1e3);
        progress();
    }
    Trained { lstm: trainer.network(), curve, ms_per_iteration: median(&mut times) }
}

/// Independent policy gradient (the paper's IPG baseline): all `sensors`
/// train at once, each on its own log-probability term, against the joint
/// `H(Z | y)`. `robot` are episodes without frozen sensors, at least
/// `iterations · samples` of them.
///
/// # Panics
/// As [`learner`], or if `robot` is too short or holds sensors, or for [`Estimator::Counterfactual`]
/// (which branches one trained sensor's episodes).
pub fn train_independent(model: &Model, robot: &Episodes<'_>, sensors: &[usize], config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Vec<Trained> {
    let m = config.samples;
    assert!(robot.len() >= config.iterations * m && robot.sensors().is_empty());
    assert!(config.estimator != Estimator::Counterfactual, "independent policy gradient takes no counterfactual estimator");
    let mut learners: Vec<Box<dyn Learner + Send>> = sensors.iter().map(|&s| learner(starting_network(model, config, s, init_seed), config, config.learning_rate)).collect();
    let (mut scorer, mut tracks) = (Scorer::new(model, config.objective), Tracks::default());
    let mut curve = Vec::with_capacity(config.iterations);
    let mut times = Vec::with_capacity(config.iterations);
    for it in 0..config.iterations {
        let started = Instant::now();
        let batch = robot.batch(it * m, m);
        let (pool, first) = (&*batch, batch.first);
        let episodes = pool.episode_index(first)..pool.episode_index(first + m);
        for (l, &s) in learners.iter_mut().zip(sensors) {
            l.act(model, s, pool.seed(), episodes.clone(), &|b, t| pool.state(first + b, t));
        }
        let with: Vec<(usize, &Record)> = sensors.iter().copied().zip(learners.iter().map(|l| l.record())).collect();
        let h = score_batch(config.estimator, pool, first, m, &with, &mut scorer, &mut tracks.before);
        curve.push(h.iter().sum::<f64>() / m as f64);
        let direction = direction(config.estimator, &h, &tracks, model.horizon());
        for l in &mut learners {
            l.descend(&direction);
        }
        times.push(started.elapsed().as_secs_f64() * 1e3);
        progress();
    }
    let ms = median(&mut times);
    learners.into_iter().map(|l| Trained { lstm: l.network(), curve: curve.clone(), ms_per_iteration: ms }).collect()
}

/// Median of `v` (sorted in place); 0 when empty.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::world::{stream, Objective};

    /// Episodes sampled a block at a time as training reaches them are the episodes held whole: the
    /// same batches, and so the same training, beside a frozen sensor, with a block of two batches
    /// kept at a time (so that every block is sampled again on the second pass).
    #[test]
    fn training_on_episodes_sampled_in_blocks_is_training_on_them_whole() {
        use crate::training::lstm::{LstmShape, TokenMap};
        let model = Model::new(&shared::scenario::builtin("paper-stoch-small").unwrap()).unwrap();
        let frozen = Lstm::init(LstmShape { tokens: TokenMap::of(&model, 2), embedding: 8, hidden: 8 }, &mut stream(1, 2, 0));
        let config = TrainConfig { iterations: 6, samples: 4, embedding: 8, hidden: 8, ..TrainConfig::paper(Objective::Type, Estimator::Stepwise) };
        let (m, count) = (config.samples, config.iterations * config.samples);
        let whole = Episodes::within(&model, 3, &[(2, &frozen)], count, m, f64::INFINITY, 0.0);
        let block_bytes = 2.0 * m as f64 * Episodes::bytes_per_episode(model.horizon(), 1);
        let blocks = Episodes::within(&model, 3, &[(2, &frozen)], count, m, 0.0, block_bytes);
        assert!(whole.whole().is_some() && blocks.whole().is_none());
        for pass in 0..2 {
            for it in 0..config.iterations {
                let (a, b) = (whole.batch(it * m, m), blocks.batch(it * m, m));
                assert_eq!(b.len(), 2 * m, "a block of two batches");
                for e in 0..m {
                    assert_eq!(a.episode_index(a.first + e), b.episode_index(b.first + e), "pass {pass}");
                    for t in 0..model.horizon() {
                        assert_eq!((a.state(a.first + e, t), a.record(a.first + e, t)), (b.state(b.first + e, t), b.record(b.first + e, t)));
                    }
                }
            }
        }
        let start = starting_network(&model, &config, 4, 9);
        let (on_whole, on_blocks) = (train_from(&model, &whole, 4, &config, start.clone(), &|| ()), train_from(&model, &blocks, 4, &config, start, &|| ()));
        assert_eq!((on_whole.lstm, on_whole.curve), (on_blocks.lstm, on_blocks.curve));
    }
}
