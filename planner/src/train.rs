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
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::{stream, Objective};

use crate::learner::{Learner, NativeLearner};
use crate::lstm::{Lstm, LstmShape};
use crate::rollout::{score, Pool, Record};

/// Which gradient estimator to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Exactly the paper's: `H(Z | y) · ∇ log P(y_j)`.
    Paper,
    /// With the leave-one-out batch mean of `H(Z | y)` subtracted.
    Baseline,
}

impl Estimator {
    /// Every estimator.
    pub const ALL: [Estimator; 2] = [Estimator::Paper, Estimator::Baseline];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Paper => "paper",
            Estimator::Baseline => "baseline",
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
}

impl TrainConfig {
    /// The paper's settings: N = 1000, M = 100, lr = 0.001, widths 64.
    pub fn paper(objective: Objective, estimator: Estimator) -> TrainConfig {
        TrainConfig { iterations: 1000, samples: 100, learning_rate: 1e-3, estimator, objective, embedding: 64, hidden: 64, backend: Backend::Native }
    }

    /// The LSTM shape for `model`.
    pub fn shape(&self, model: &Model) -> LstmShape {
        LstmShape { observations: model.observation_count(), embedding: self.embedding, hidden: self.hidden }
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

/// Per-episode weights of the score-function terms: `∂Ĥ/∂ log P(y_b)`.
fn weights(estimator: Estimator, h: &[f64]) -> Vec<f64> {
    let m = h.len() as f64;
    match estimator {
        Estimator::Paper => h.iter().map(|x| x / m).collect(),
        Estimator::Baseline => {
            let total: f64 = h.iter().sum();
            h.iter().map(|x| (x - (total - x) / (m - 1.0).max(1.0)) / m).collect()
        }
    }
}

/// The initial network of `sensor` for a training seeded by `init_seed`.
pub fn initial_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    let id = model.sensors()[sensor].id as u64;
    Lstm::init(config.shape(model), &mut stream(init_seed, id, 0))
}
/// A learner for `lstm` in `config`'s backend.
///
/// # Panics
/// If the backend is a torch one and this build lacks the `torch` feature
/// (callers check with [`Backend::check`] first).
pub fn learner(lstm: Lstm, config: &TrainConfig) -> Box<dyn Learner> {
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
    learner: Box<dyn Learner>,
    filter: ForwardFilter<'a>,
    step: Vec<SensorObservation>,
}

impl<'a> CandidateTrainer<'a> {
    /// A fresh network for the candidate at model position `sensor`, beside the pool's frozen sensors.
    ///
    /// # Panics
    /// As [`learner`].
    pub fn new(model: &'a Model, pool: &'a Pool, sensor: usize, config: &TrainConfig, init_seed: u64) -> Self {
        let learner = learner(initial_network(model, config, sensor, init_seed), config);
        CandidateTrainer { model, pool, sensor, config: *config, learner, filter: config.objective.filter(model), step: Vec::new() }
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
        let h: Vec<f64> = (0..m)
            .map(|b| score(model, self.config.objective, pool, first + b, &[(self.sensor, record)], b, &mut self.filter, &mut self.step).entropy_bits)
            .collect();
        self.learner.descend(&weights(self.config.estimator, &h));
        h.iter().sum::<f64>() / m as f64
    }

    /// The network as trained so far.
    pub fn network(&self) -> Lstm {
        self.learner.network()
    }
}

/// Trains the candidate at model position `sensor` beside the pool's frozen
/// sensors for `config.iterations` iterations; the pool must hold
/// `iterations · samples` episodes. Calls `progress` after every iteration.
pub fn train_candidate(model: &Model, pool: &Pool, sensor: usize, config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Trained {
    let mut trainer = CandidateTrainer::new(model, pool, sensor, config, init_seed);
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
    let mut learners: Vec<Box<dyn Learner>> = sensors.iter().map(|&s| learner(initial_network(model, config, s, init_seed), config)).collect();
    let (mut filter, mut step) = (config.objective.filter(model), Vec::new());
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
        let h: Vec<f64> = (0..m).map(|b| score(model, config.objective, robot, first + b, &with, b, &mut filter, &mut step).entropy_bits).collect();
        curve.push(h.iter().sum::<f64>() / m as f64);
        let w = weights(config.estimator, &h);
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
        let p = weights(Estimator::Paper, &h);
        assert!((p[2] - 0.3).abs() < 1e-12);
        let b = weights(Estimator::Baseline, &h);
        // Leave-one-out: (0.9 − (0.2 + 0.4)/2) / 3.
        assert!((b[2] - 0.2).abs() < 1e-12);
        assert!((median(&mut [3.0, 1.0, 2.0]) - 2.0).abs() < 1e-12);
    }
}

