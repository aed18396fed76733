//! Training LSTM sensing policies with the paper's entropy policy gradient.
//!
//! The estimator (eq. 11–12 of the paper):
//! `∇_θj H(Z | Y) = E_y[ H(Z | y) · Σ_t ∇_θj log π_θj(a_t | history_t) ]`,
//! where `y` holds the observations of the frozen, already selected sensors
//! and of candidate `j`, `H(Z | y)` is exact (forward filter), and only `j`
//! is differentiated. [`Estimator::Baseline`] subtracts the leave-one-out
//! batch mean of `H(Z | y)`, which keeps the estimator unbiased and lowers its
//! variance.
//!
//! A key design decision made here is the [`Pool`]: the robot's trajectory
//! and the frozen sensors' records in episode `i` do not depend on the
//! candidate (see [`crate::episode`]), so a round samples them once, for all
//! its `N · M` training episodes, and every candidate of the round trains on
//! the same episodes. Iteration `τ` uses pool episodes `τM … (τ+1)M − 1`: every
//! iteration still sees fresh samples, exactly as in the paper, but the
//! frozen LSTMs run once per round instead of once per candidate and
//! iteration, and candidates are compared on common random numbers.

use std::ops::Range;
use std::time::Instant;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::{Objective, Outcome};
use shared::world::{sample_robot, stream};
use shared::{Observation, ViewAction};

use crate::lstm::{token, Adam, BackwardWork, InputTable, Lstm, LstmShape, Trace, ACTIONS, START_TOKEN};
use crate::policy::draw_action;

/// Episodes sampled together by one worker.
const CHUNK: usize = 128;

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

/// The robot's trajectories and a fixed set of sensors' records over a
/// contiguous range of episodes of one seed.
#[derive(Clone, Debug)]
pub struct Pool {
    seed: u64,
    first: u64,
    count: usize,
    horizon: usize,
    sensors: Vec<usize>,
    states: Vec<u32>,
    actions: Vec<ViewAction>,
    observations: Vec<Observation>,
}

impl Pool {
    /// Samples episodes `first .. first + count` of `seed` with `sensors`
    /// (model position, policy) acting. Parallel, and identical for any
    /// number of threads.
    pub fn generate(model: &Model, seed: u64, sensors: &[(usize, &Lstm)], first: u64, count: usize) -> Pool {
        let horizon = model.horizon();
        let n = sensors.len();
        let chunks: Vec<(Vec<u32>, Vec<ViewAction>, Vec<Observation>)> = (0..count.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let start = c * CHUNK;
                let len = CHUNK.min(count - start);
                let episodes = first + start as u64..first + (start + len) as u64;
                let mut states = Vec::with_capacity(len * horizon);
                let mut path = Vec::with_capacity(horizon);
                for e in episodes.clone() {
                    sample_robot(model, seed, e, &mut path);
                    states.extend(path.iter().map(|&s| s as u32));
                }
                let mut actions = vec![ViewAction::NW; len * horizon * n];
                let mut observations = vec![Observation::NULL; len * horizon * n];
                let mut rollout = Rollout::default();
                for (k, &(sensor, lstm)) in sensors.iter().enumerate() {
                    rollout.run(model, lstm, sensor, seed, episodes.clone(), |b, t| states[b * horizon + t] as usize);
                    for b in 0..len {
                        for t in 0..horizon {
                            actions[(b * horizon + t) * n + k] = rollout.record.actions[t * len + b];
                            observations[(b * horizon + t) * n + k] = rollout.record.observations[t * len + b];
                        }
                    }
                }
                (states, actions, observations)
            })
            .collect();
        let mut pool = Pool {
            seed,
            first,
            count,
            horizon,
            sensors: sensors.iter().map(|s| s.0).collect(),
            states: Vec::with_capacity(count * horizon),
            actions: Vec::with_capacity(count * horizon * n),
            observations: Vec::with_capacity(count * horizon * n),
        };
        for (s, a, o) in chunks {
            pool.states.extend(s);
            pool.actions.extend(a);
            pool.observations.extend(o);
        }
        pool
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the pool holds no episode.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The seed its episodes come from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Global index of pool episode `e`.
    pub fn episode_index(&self, e: usize) -> u64 {
        self.first + e as u64
    }

    /// Model positions of the pooled sensors.
    pub fn sensors(&self) -> &[usize] {
        &self.sensors
    }

    /// State of pool episode `e` at step `t`.
    pub fn state(&self, e: usize, t: usize) -> usize {
        self.states[e * self.horizon + t] as usize
    }

    /// The pooled sensors' actions and observations in episode `e` at step `t`.
    pub fn record(&self, e: usize, t: usize) -> (&[ViewAction], &[Observation]) {
        let n = self.sensors.len();
        let i = (e * self.horizon + t) * n;
        (&self.actions[i..i + n], &self.observations[i..i + n])
    }
}

/// What one sensor did in a batch of episodes, step-major: entry `t · batch + b`
/// is step `t` of batch episode `b`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Record {
    /// Episodes in the batch.
    pub batch: usize,
    /// Actions taken.
    pub actions: Vec<ViewAction>,
    /// Observations received.
    pub observations: Vec<Observation>,
}

impl Record {
    /// The tokens the policy was fed, step-major: the start token at step 0,
    /// then the previous step's (action, observation).
    pub fn tokens(&self, observations: usize) -> Vec<u32> {
        let steps = self.actions.len() / self.batch.max(1);
        let mut tokens = vec![START_TOKEN; self.batch];
        let fed = (steps.saturating_sub(1)) * self.batch;
        tokens.extend(self.actions[..fed].iter().zip(&self.observations[..fed]).map(|(&a, &o)| token(a, o, observations)));
        tokens
    }
}

/// The per-episode random streams of a batch and the tokens they produce.
///
/// Every backend samples through this one type, so given the same action
/// probabilities all backends draw the same actions and observations, and
/// they draw exactly as [`crate::episode::Sampler`] does.
#[derive(Default)]
pub struct Draws {
    rngs: Vec<ChaCha8Rng>,
    tokens: Vec<u32>,
    sensor: usize,
}

impl Draws {
    /// Starts `episodes` of `seed` for model sensor `sensor`: clears `record`
    /// and sets every episode's first token to the start token.
    pub fn start(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, record: &mut Record) {
        let id = model.sensors()[sensor].id as u64;
        self.sensor = sensor;
        self.rngs.clear();
        self.rngs.extend(episodes.map(|e| stream(seed, id, e)));
        self.tokens.clear();
        self.tokens.resize(self.rngs.len(), START_TOKEN);
        record.batch = self.rngs.len();
        record.actions.clear();
        record.observations.clear();
    }

    /// The tokens to feed at the coming step, one per episode.
    pub fn tokens(&self) -> &[u32] {
        &self.tokens
    }

    /// Step `t`: draws each episode's action from `probs` (`batch × 4`),
    /// samples its observation with the robot in `state(b, t)`, appends both
    /// to `record` and sets the next tokens.
    pub fn step(&mut self, model: &Model, t: usize, probs: &[f32], state: impl Fn(usize, usize) -> usize, record: &mut Record) {
        let n_obs = model.observation_count();
        for (k, rng) in self.rngs.iter_mut().enumerate() {
            let p = &probs[k * ACTIONS..(k + 1) * ACTIONS];
            let p = [p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64];
            let action = draw_action(&p, rng.random());
            let o = model.sample_observation(self.sensor, action, state(k, t), rng);
            record.actions.push(action);
            record.observations.push(o);
            self.tokens[k] = token(action, o, n_obs);
        }
    }
}

/// One native LSTM acting in a batch of episodes: what it did and the
/// recorded forward pass.
#[derive(Default)]
pub struct Rollout {
    /// The forward pass, for back-propagation.
    pub trace: Trace,
    /// Input rows of the tokens met.
    pub table: InputTable,
    /// Actions and observations.
    pub record: Record,
    draws: Draws,
}

impl Rollout {
    /// Runs `lstm` as sensor position `sensor` over `episodes` of `seed`,
    /// the robot being in `state(b, t)` at step `t` of batch episode `b`.
    pub fn run(&mut self, model: &Model, lstm: &Lstm, sensor: usize, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) {
        let b = (episodes.end - episodes.start) as usize;
        self.table.clear();
        self.trace.start(b, lstm.shape().hidden);
        self.draws.start(model, sensor, seed, episodes, &mut self.record);
        for t in 0..model.horizon() {
            let probs = self.trace.step(lstm, &mut self.table, self.draws.tokens());
            self.draws.step(model, t, probs, &state, &mut self.record);
        }
    }
}

/// Filters pool episode `e` with the pooled sensors plus `extra`
/// (sensor position and its record, in which `e` is batch episode `b`).
pub fn score(
    model: &Model,
    objective: Objective,
    pool: &Pool,
    e: usize,
    extra: &[(usize, &Record)],
    b: usize,
    filter: &mut ForwardFilter<'_>,
    step: &mut Vec<SensorObservation>,
) -> Outcome {
    filter.reset();
    for t in 0..model.horizon() {
        step.clear();
        let (actions, observations) = pool.record(e, t);
        for ((&sensor, &action), &observation) in pool.sensors.iter().zip(actions).zip(observations) {
            step.push(SensorObservation { sensor, action, observation });
        }
        for &(sensor, r) in extra {
            let i = t * r.batch + b;
            step.push(SensorObservation { sensor, action: r.actions[i], observation: r.observations[i] });
        }
        filter.step(step).expect("sampled observations are possible under the model");
    }
    Outcome {
        entropy_bits: objective.entropy_bits(filter),
        true_type: model.state_type(pool.state(e, 0)),
        map_type: filter.map_type(),
    }
}

/// Outcomes of every pool episode with `extra` LSTMs acting beside the pooled sensors.
pub fn evaluate_on_pool(model: &Model, objective: Objective, pool: &Pool, extra: &[(usize, &Lstm)]) -> Vec<Outcome> {
    let chunks: Vec<Vec<Outcome>> = (0..pool.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let start = c * CHUNK;
            let len = CHUNK.min(pool.len() - start);
            let episodes = pool.episode_index(start)..pool.episode_index(start + len);
            let rollouts: Vec<Rollout> = extra
                .iter()
                .map(|&(sensor, lstm)| {
                    let mut r = Rollout::default();
                    r.run(model, lstm, sensor, pool.seed, episodes.clone(), |b, t| pool.state(start + b, t));
                    r
                })
                .collect();
            let with: Vec<(usize, &Record)> = extra.iter().map(|e| e.0).zip(rollouts.iter().map(|r| &r.record)).collect();
            let mut filter = objective.filter(model);
            let mut step = Vec::new();
            (0..len).map(|b| score(model, objective, pool, start + b, &with, b, &mut filter, &mut step)).collect()
        })
        .collect();
    chunks.into_iter().flatten().collect()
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

/// `∂J/∂logits` for `J = Σ_b w_b Σ_t log π(a_t^b)`: `w_b (onehot(a) − π)`.
fn dlogits(rollout: &Rollout, w: &[f64], out: &mut Vec<f32>) {
    let b = rollout.trace.batch;
    out.clear();
    out.resize(rollout.trace.probs.len(), 0.0);
    for (i, (&a, p)) in rollout.record.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).enumerate() {
        let wb = w[i % b] as f32;
        for k in 0..ACTIONS {
            let onehot = if k == a.index() { 1.0 } else { 0.0 };
            out[i * ACTIONS + k] = wb * (onehot - p[k]);
        }
    }
}

/// The initial network of `sensor` for a training seeded by `init_seed`.
pub fn initial_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    let id = model.sensors()[sensor].id as u64;
    Lstm::init(config.shape(model), &mut stream(init_seed, id, 0))
}

/// A sensing policy under training, in one [`Backend`].
///
/// Each iteration, [`act`](Self::act) runs the policy in a batch of
/// episodes, then [`descend`](Self::descend) takes one Adam step along
/// `∇ Σ_b w_b Σ_t log π(a_t^b | history)` over that batch, which with the
/// weights of the [`Estimator`] is the estimate of `∇ H(Z | Y)`. Both backends
/// draw through [`Draws`] and use Adam with PyTorch's defaults, so they
/// differ only in floating-point rounding.
pub trait Learner {
    /// Runs the policy as model sensor `sensor` in `episodes` of `seed`,
    /// the robot being in `state(b, t)` at step `t` of batch episode `b`.
    fn act(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, state: &dyn Fn(usize, usize) -> usize);
    /// What the last [`act`](Self::act) recorded.
    fn record(&self) -> &Record;
    /// One optimiser step on the last batch with per-episode weights `w`.
    fn descend(&mut self, w: &[f64]);
    /// The current parameters as a native network.
    fn network(&self) -> Lstm;
}

/// The hand-written BPTT of [`crate::lstm`].
struct NativeLearner {
    lstm: Lstm,
    adam: Adam,
    rollout: Rollout,
    work: BackwardWork,
    grad: Vec<f32>,
    dlogits: Vec<f32>,
}

impl Learner for NativeLearner {
    fn act(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, state: &dyn Fn(usize, usize) -> usize) {
        self.rollout.run(model, &self.lstm, sensor, seed, episodes, state);
    }
    fn record(&self) -> &Record {
        &self.rollout.record
    }
    fn descend(&mut self, w: &[f64]) {
        dlogits(&self.rollout, w, &mut self.dlogits);
        self.grad.fill(0.0);
        self.lstm.backward(&self.rollout.trace, &self.rollout.table, &self.dlogits, &mut self.grad, &mut self.work);
        self.adam.step(self.lstm.parameters_mut(), &self.grad);
    }
    fn network(&self) -> Lstm {
        self.lstm.clone()
    }
}

/// A learner for `lstm` in `config`'s backend.
///
/// # Panics
/// If the backend is a torch one and this build lacks the `torch` feature
/// (callers check with [`Backend::check`] first).
pub fn learner(lstm: Lstm, config: &TrainConfig) -> Box<dyn Learner> {
    match config.backend {
        Backend::Native => {
            let n = lstm.parameters().len();
            Box::new(NativeLearner { adam: Adam::new(n, config.learning_rate), lstm, rollout: Rollout::default(), work: BackwardWork::default(), grad: vec![0.0; n], dlogits: Vec::new() })
        }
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
        self.learner.act(model, self.sensor, pool.seed, pool.episode_index(first)..pool.episode_index(first + m), &|b, t| pool.state(first + b, t));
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
            l.act(model, s, robot.seed, episodes.clone(), &|b, t| robot.state(first + b, t));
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
    use crate::lstm::FrozenLstm;
    use crate::team::{Participant, PolicyTeam};
    use shared::scenario::builtin;
    use shared::world::{Stream, Team, World};

    /// A team that records what its members did, for comparison.
    struct Recorder<T> {
        inner: T,
        actions: Vec<ViewAction>,
        observations: Vec<Observation>,
    }

    impl<T: Team> Team for Recorder<T> {
        type Error = T::Error;
        fn sensors(&self) -> &[usize] {
            self.inner.sensors()
        }
        fn begin(&mut self, e: u64, streams: &mut [Stream]) -> Result<(), T::Error> {
            self.actions.clear();
            self.observations.clear();
            self.inner.begin(e, streams)
        }
        fn act(&mut self, t: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<(), T::Error> {
            self.inner.act(t, streams, views)
        }
        fn observe(&mut self, t: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], fused: &mut [bool]) -> Result<(), T::Error> {
            self.actions.extend(views.iter().map(|v| v.unwrap()));
            self.observations.extend(observations.iter().map(|o| o.unwrap()));
            self.inner.observe(t, views, observations, fused)
        }
    }

    #[test]
    fn pool_and_rollout_match_the_world_loop() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let config = TrainConfig { embedding: 16, hidden: 8, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
        let (a, b) = (initial_network(&model, &config, 2, 1), initial_network(&model, &config, 4, 1));
        let pool = Pool::generate(&model, 9, &[(2, &a)], 10, 300);
        let outcomes = evaluate_on_pool(&model, Objective::Type, &pool, &[(4, &b)]);
        let (fa, fb) = (FrozenLstm::new(a), FrozenLstm::new(b));
        let participants = [Participant { sensor: 2, policy: &fa }, Participant { sensor: 4, policy: &fb }];
        let mut team = Recorder { inner: PolicyTeam::new(&participants), actions: Vec::new(), observations: Vec::new() };
        let mut world = World::new(&model, Objective::Type);
        for (e, o) in outcomes.iter().enumerate() {
            let outcome = world.run(&mut team, 9, 10 + e as u64, |_, _| ()).unwrap();
            for t in 0..model.horizon() {
                assert_eq!(pool.state(e, t), world.states()[t]);
                let (acts, obs) = pool.record(e, t);
                assert_eq!((acts[0], obs[0]), (team.actions[t * 2], team.observations[t * 2]));
            }
            assert_eq!(*o, outcome);
        }
    }

    #[test]
    fn record_tokens_are_what_the_policy_was_fed() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let config = TrainConfig { embedding: 8, hidden: 8, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
        let lstm = initial_network(&model, &config, 3, 2);
        let pool = Pool::generate(&model, 1, &[], 0, 7);
        let mut rollout = Rollout::default();
        rollout.run(&model, &lstm, 3, 1, 0..7, |b, t| pool.state(b, t));
        let tokens = rollout.record.tokens(model.observation_count());
        assert_eq!(tokens.len(), 7 * model.horizon());
        for b in 0..7 {
            assert_eq!(tokens[b], START_TOKEN);
            for t in 1..model.horizon() {
                let i = (t - 1) * 7 + b;
                assert_eq!(tokens[t * 7 + b], token(rollout.record.actions[i], rollout.record.observations[i], model.observation_count()));
            }
        }
        // The trace saw the same rows: its table holds exactly the distinct tokens.
        let mut distinct = tokens.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(rollout.table.len(), distinct.len());
    }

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
