//! Training LSTM sensing policies with the paper's entropy policy gradient.
//!
//! The estimator (eq. 11–12 of the paper):
//! `∇_θj H(Z | Y) = E_y[ H(Z | y) · Σ_t ∇_θj log π_θj(a_t | history_t) ]`,
//! where `y` holds the observations of the frozen, already selected sensors
//! and of candidate `j`, `H(Z | y)` is exact (forward filter), and only `j`
//! is differentiated. [`Estimator::Baseline`] subtracts the leave-one-out
//! batch mean of `H(Z | y)`, which keeps the estimator unbiased and lowers its
//! variance.
//!//!
//! The pieces below both backends live in [`crate::rollout`] (batches of
//! episodes) and [`crate::learner`] (the [`Learner`] trait and the native
//! learner); this module picks a backend ([`learner`]) and runs the loops.

use std::time::Instant;

use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::world::{derive_seed, stream, Objective, SeedPurpose};

use crate::learner::{Learner, NativeLearner};
use crate::lstm::{Lstm, LstmShape, TokenMap};
use crate::myopic::Myopic;
use crate::policy::SensingPolicy;
use crate::rollout::{teach, Pool, Record, Scorer};

/// Which gradient estimator to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Exactly the paper's: `H(Z | y) · ∇ log P(y_j)`.
    Paper,
    /// With the leave-one-out batch mean of `H(Z | y)` subtracted.
    Baseline,
    /// Per step: the term of `a_t` weighted by `H(Z | y) − H(Z | y_{0:t−1})` (the objective before
    /// step `t`, which `a_t` cannot change), less the leave-one-out batch mean of the same.
    Stepwise,
}

impl Estimator {
    /// Every estimator.
    pub const ALL: [Estimator; 3] = [Estimator::Paper, Estimator::Baseline, Estimator::Stepwise];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Paper => "paper",
            Estimator::Baseline => "baseline",
            Estimator::Stepwise => "stepwise",
        }
    }
}

/// Which implementation of the LSTM trains the policies (see [`Learner`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The hand-written LSTM and BPTT of [`crate::lstm`].
    #[default]
    Native,
    /// The same network on libtorch, on the CPU (feature `torch`).
    TorchCpu,
    /// The same network on libtorch, on the first CUDA device (feature `torch`).
    TorchCuda,
}

impl Backend {
    /// An error unless this build and machine can run the backend.
    pub fn check(self) -> Result<(), String> {
        match self {
            Backend::Native => Ok(()),
            #[cfg(feature = "torch")]
            Backend::TorchCpu => Ok(()),
            #[cfg(feature = "torch")]
            Backend::TorchCuda => {
                crate::torch_lstm::load_cuda().map_err(|e| format!("--device cuda: {e}"))?;
                if tch::Cuda::is_available() {
                    Ok(())
                } else {
                    Err("--device cuda: libtorch sees no CUDA device".into())
                }
            }
            #[cfg(not(feature = "torch"))]
            _ => Err("--backend torch: this build has no libtorch; run scripts/setup-libtorch.sh, then build with `--features torch`".into()),
        }
    }

    /// [`check`](Self::check)s the backend and readies it for a planner
    /// that trains one candidate per worker thread (libtorch on the CPU gets
    /// one intra-op thread, so it does not compete with the workers).
    pub fn activate(self) -> Result<(), String> {
        self.check()?;
        #[cfg(feature = "torch")]
        if self == Backend::TorchCpu {
            tch::set_num_threads(1);
        }
        Ok(())
    }
}

/// Hyper-parameters of one training.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Policy-gradient iterations `N`.
    pub iterations: usize,
    /// Episodes per iteration `M`.
    pub samples: usize,
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Gradient estimator.
    pub estimator: Estimator,
    /// What the sensors infer.
    pub objective: Objective,
    /// Embedding width.
    pub embedding: usize,
    /// LSTM hidden width.
    pub hidden: usize,
    /// Which implementation trains the policies.
    #[serde(default)]
    pub backend: Backend,
    /// Iterations of supervised imitation of the myopic policy (`crate::myopic`) before the policy
    /// gradient, each on `samples` episodes of its own; 0: start from the random initial network.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub imitate_myopic: usize,
    /// After a warm start, keep the imitated network instead of the policy gradient's result when it
    /// scores better on the evaluation episodes (`imas2 plan --keep-warm-start`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_warm_start: bool,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl TrainConfig {
    /// The paper's settings: N = 1000, M = 100, lr = 0.001, widths 64.
    pub fn paper(objective: Objective, estimator: Estimator) -> TrainConfig {
        TrainConfig { iterations: 1000, samples: 100, learning_rate: 1e-3, estimator, objective, embedding: 64, hidden: 64, backend: Backend::Native, imitate_myopic: 0, keep_warm_start: false }
    }

    /// An error naming the command-line option of the first setting no
    /// training can run with.
    pub fn check(&self) -> Result<(), String> {
        if self.iterations == 0 {
            return Err("--iterations must be at least 1".into());
        }
        if self.samples < 2 {
            return Err("--samples must be at least 2 (the estimators compare episodes of a batch)".into());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!("--learning-rate: {} is not a positive number", self.learning_rate));
        }
        if self.hidden == 0 || self.embedding == 0 {
            return Err(format!("--hidden and --embedding must be at least 1 (got {} and {})", self.hidden, self.embedding));
        }
        Ok(())
    }

    /// The LSTM shape of the sensor at model position `sensor`.
    pub fn shape(&self, model: &Model, sensor: usize) -> LstmShape {
        LstmShape { tokens: TokenMap::of(model, sensor), embedding: self.embedding, hidden: self.hidden }
    }
}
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

/// Weights of the score-function terms, one per step and episode
/// (step-major, `steps · M`): `∂Ĥ/∂ log π(a_t^b | history)`.
///
/// `h[b]` is episode `b`'s final objective; `before[b · steps + t]` is the
/// objective of the filter before step `t`'s observations (needed by
/// [`Estimator::Stepwise`] only).
fn weights(estimator: Estimator, h: &[f64], before: &[f64], steps: usize) -> Vec<f64> {
    let m = h.len();
    let mf = m as f64;
    let loo = |total: f64, x: f64| (total - x) / (mf - 1.0).max(1.0);
    let per_episode: Vec<f64> = match estimator {
        Estimator::Paper => h.iter().map(|x| x / mf).collect(),
        Estimator::Baseline => {
            let total: f64 = h.iter().sum();
            h.iter().map(|&x| (x - loo(total, x)) / mf).collect()
        }
        Estimator::Stepwise => {
            // Advantage of a_t: H_T − H_t, less the other episodes' mean of the same.
            let mut w = vec![0.0; steps * m];
            for t in 0..steps {
                let gain: Vec<f64> = (0..m).map(|b| h[b] - before[b * steps + t]).collect();
                let total: f64 = gain.iter().sum();
                for b in 0..m {
                    w[t * m + b] = (gain[b] - loo(total, gain[b])) / mf;
                }
            }
            return w;
        }
    };
    (0..steps).flat_map(|_| per_episode.iter().copied()).collect()
}

/// The estimate of `∇ E[H(· | Y)]` with respect to `lstm`'s parameters that
/// `config.estimator` makes from pool episodes `first..first + config.samples`
/// (the candidate at model position `sensor` beside the pool's frozen sensors),
/// without a step: what an iteration descends along, for checking.
pub fn estimated_gradient(model: &Model, pool: &Pool, sensor: usize, config: &TrainConfig, lstm: &Lstm, first: usize) -> Vec<f32> {
    let m = config.samples;
    let mut learner = NativeLearner::new(lstm.clone(), config.learning_rate);
    learner.act(model, sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &|b, t| pool.state(first + b, t));
    let (mut scorer, mut before) = (Scorer::new(model, config.objective), Vec::new());
    let h = score_batch(config.estimator, pool, first, m, &[(sensor, learner.record())], &mut scorer, &mut before);
    learner.gradient(&weights(config.estimator, &h, &before, model.horizon())).to_vec()
}

/// Scores batch episodes `first..first + m` of `pool` with `extra` beside the
/// pooled sensors: the final objectives, and the objectives before each step
/// when `estimator` needs them.
fn score_batch(estimator: Estimator, pool: &Pool, first: usize, m: usize, extra: &[(usize, &Record)], scorer: &mut Scorer<'_>, before: &mut Vec<f64>) -> Vec<f64> {
    before.clear();
    let track = estimator == Estimator::Stepwise;
    scorer.score(pool, first, m, extra, track.then_some(before)).iter().map(|o| o.entropy_bits).collect()
}

/// The initial network of `sensor` for a training seeded by `init_seed`.
pub fn initial_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    let id = model.sensors()[sensor].id as u64;
    Lstm::init(config.shape(model, sensor), &mut stream(init_seed, id, 0))
}

/// The network the policy gradient starts from: the initial network, after
/// `config.imitate_myopic` iterations of imitation of the myopic policy
/// when asked for. The imitation's episodes come from `init_seed` too.
pub fn starting_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    let lstm = initial_network(model, config, sensor, init_seed);
    if config.imitate_myopic == 0 {
        return lstm;
    }
    let robot = Pool::generate(model, derive_seed(init_seed, SeedPurpose::Imitation, 0), &[], 0, config.imitate_myopic * config.samples);
    imitate(model, lstm, &Myopic::new(model, sensor), sensor, config, &robot, config.imitate_myopic)
}

/// Behaviour cloning: `iterations` optimiser steps, each maximising the
/// log-likelihood of `teacher`'s actions on `config.samples` of its own
/// episodes from `robot` (which holds at least `iterations · samples`).
pub fn imitate(model: &Model, lstm: Lstm, teacher: &dyn SensingPolicy, sensor: usize, config: &TrainConfig, robot: &Pool, iterations: usize) -> Lstm {
    let m = config.samples;
    let mut learner = learner(lstm, config);
    // Descending on −mean log-likelihood per episode.
    let w = vec![-1.0 / m as f64; model.horizon() * m];
    for it in 0..iterations {
        let first = it * m;
        let record = teach(model, teacher, sensor, robot.seed(), robot.episode_index(first)..robot.episode_index(first + m), |b, t| robot.state(first + b, t));
        learner.replay(&record);
        learner.descend(&w);
    }
    learner.network()
}
/// A learner for `lstm` in `config`'s backend.
///
/// # Panics
/// If the backend is a torch one and this build lacks the `torch` feature
/// (callers check with [`Backend::check`] first).
pub fn learner(lstm: Lstm, config: &TrainConfig) -> Box<dyn Learner + Send> {
    match config.backend {
        Backend::Native => Box::new(NativeLearner::new(lstm, config.learning_rate)),
        #[cfg(feature = "torch")]
        Backend::TorchCpu => Box::new(crate::torch_lstm::TorchLearner::new(&lstm, config.learning_rate, tch::Device::Cpu)),
        #[cfg(feature = "torch")]
        Backend::TorchCuda => Box::new(crate::torch_lstm::TorchLearner::new(&lstm, config.learning_rate, tch::Device::Cuda(0))),
        #[cfg(not(feature = "torch"))]
        Backend::TorchCpu | Backend::TorchCuda => panic!("{}", Backend::check(config.backend).unwrap_err()),
    }
}

/// One candidate's training state: its learner and reusable buffers.
pub struct CandidateTrainer<'a> {
    model: &'a Model,
    pool: &'a Pool,
    sensor: usize,
    config: TrainConfig,
    learner: Box<dyn Learner + Send>,
    scorer: Scorer<'a>,
    before: Vec<f64>,
}

impl<'a> CandidateTrainer<'a> {
    /// A fresh network for the candidate at model position `sensor`, beside the pool's frozen sensors.
    ///
    /// # Panics
    /// As [`learner`].
    pub fn new(model: &'a Model, pool: &'a Pool, sensor: usize, config: &TrainConfig, init_seed: u64) -> Self {
        Self::from_network(model, pool, sensor, config, starting_network(model, config, sensor, init_seed))
    }

    /// Training of `lstm` as the candidate at model position `sensor`, beside the pool's frozen sensors.
    ///
    /// # Panics
    /// As [`learner`].
    pub fn from_network(model: &'a Model, pool: &'a Pool, sensor: usize, config: &TrainConfig, lstm: Lstm) -> Self {
        let learner = learner(lstm, config);
        CandidateTrainer { model, pool, sensor, config: *config, learner, scorer: Scorer::new(model, config.objective), before: Vec::new() }
    }

    /// Iteration `it`: samples pool episodes `it·M … (it+1)·M − 1` with the
    /// current policy, estimates the gradient and takes one Adam step.
    /// Returns the batch estimate of the objective, bits.
    ///
    /// # Panics
    /// If the pool does not hold those episodes.
    pub fn iteration(&mut self, it: usize) -> f64 {
        let (model, pool, m) = (self.model, self.pool, self.config.samples);
        let first = it * m;
        assert!(pool.len() >= first + m, "pool of {} episodes has no iteration {it} of {m}", pool.len());
        self.learner.act(model, self.sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &|b, t| pool.state(first + b, t));
        let record = self.learner.record();
        let h = score_batch(self.config.estimator, pool, first, m, &[(self.sensor, record)], &mut self.scorer, &mut self.before);
        self.learner.descend(&weights(self.config.estimator, &h, &self.before, model.horizon()));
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
        self.learner.release_buffers();
    }

    /// The optimiser's state (`None` for a backend that cannot hand it over): with [`network`](Self::network),
    /// what [`restore_optimiser`](Self::restore_optimiser) needs to go on elsewhere exactly as here.
    pub fn optimiser_state(&self) -> Option<crate::adam::AdamState> {
        self.learner.optimiser_state()
    }

    /// Goes on from `state`, taken from a trainer of the same candidate whose network this one was made from.
    pub fn restore_optimiser(&mut self, state: crate::adam::AdamState) -> Result<(), String> {
        self.learner.restore_optimiser(state)
    }
}

/// Trains the candidate at model position `sensor` beside the pool's frozen
/// sensors for `config.iterations` iterations; the pool must hold
/// `iterations · samples` episodes. Calls `progress` after every iteration.
pub fn train_candidate(model: &Model, pool: &Pool, sensor: usize, config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Trained {
    train_from(model, pool, sensor, config, starting_network(model, config, sensor, init_seed), progress)
}

/// [`train_candidate`] from the given network instead of a fresh one.
pub fn train_from(model: &Model, pool: &Pool, sensor: usize, config: &TrainConfig, lstm: Lstm, progress: &(dyn Fn() + Sync)) -> Trained {
    let mut trainer = CandidateTrainer::from_network(model, pool, sensor, config, lstm);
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
/// `H(Z | y)`. `robot` is a pool without sensors holding at least
/// `iterations · samples` episodes.
///
/// # Panics
/// As [`learner`], or if `robot` is too short or holds sensors.
pub fn train_independent(model: &Model, robot: &Pool, sensors: &[usize], config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Vec<Trained> {
    let m = config.samples;
    assert!(robot.len() >= config.iterations * m && robot.sensors().is_empty());
    let mut learners: Vec<Box<dyn Learner + Send>> = sensors.iter().map(|&s| learner(starting_network(model, config, s, init_seed), config)).collect();
    let (mut scorer, mut before) = (Scorer::new(model, config.objective), Vec::new());
    let mut curve = Vec::with_capacity(config.iterations);
    let mut times = Vec::with_capacity(config.iterations);
    for it in 0..config.iterations {
        let started = Instant::now();
        let first = it * m;
        let episodes = robot.episode_index(first)..robot.episode_index(first + m);
        for (l, &s) in learners.iter_mut().zip(sensors) {
            l.act(model, s, robot.seed(), episodes.clone(), &|b, t| robot.state(first + b, t));
        }
        let with: Vec<(usize, &Record)> = sensors.iter().copied().zip(learners.iter().map(|l| l.record())).collect();
        let h = score_batch(config.estimator, robot, first, m, &with, &mut scorer, &mut before);
        curve.push(h.iter().sum::<f64>() / m as f64);
        let w = weights(config.estimator, &h, &before, model.horizon());
        for l in &mut learners {
            l.descend(&w);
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

    #[test]
    fn estimator_weights() {
        let h = [0.2, 0.4, 0.9];
        let p = weights(Estimator::Paper, &h, &[], 2);
        // Every step of an episode has its weight.
        assert!((p[2] - 0.3).abs() < 1e-12 && (p[5] - 0.3).abs() < 1e-12);
        let b = weights(Estimator::Baseline, &h, &[], 2);
        // Leave-one-out: (0.9 − (0.2 + 0.4)/2) / 3.
        assert!((b[2] - 0.2).abs() < 1e-12 && (b[5] - 0.2).abs() < 1e-12);
        // Stepwise, step 1 with entropies before it 0.5, 0.5, 0.3: gains −0.3, −0.1, 0.6;
        // episode 2: (0.6 − (−0.3 − 0.1)/2) / 3.
        let s = weights(Estimator::Stepwise, &h, &[0.0, 0.5, 0.0, 0.5, 0.0, 0.3], 2);
        assert!((s[3 + 2] - 0.8 / 3.0).abs() < 1e-12, "{s:?}");
        // Step 0 (constant before it) is the leave-one-out baseline of the final entropies.
        assert!((s[2] - 0.2).abs() < 1e-12);
        assert!((median(&mut [3.0, 1.0, 2.0]) - 2.0).abs() < 1e-12);
    }
}

