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
use shared::{Observation, ViewAction};

use crate::episode::{sample_robot, stream};
use crate::evaluate::{Objective, Outcome};
use crate::lstm::{token, Adam, BackwardWork, InputTable, Lstm, LstmShape, Trace, ACTIONS, START_TOKEN};
use crate::policy::draw_action;

/// Episodes sampled together by one worker.
const CHUNK: usize = 128;

/// Which gradient estimator to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Exactly the paper's: `H(Z | y) · ∇ log P(y_j)`.
    Paper,
    /// With the leave-one-out batch mean of `H(Z | y)` subtracted.
    Baseline,
}

/// Which implementation computes the policy gradient.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The hand-written BPTT of [`crate::lstm`].
    #[default]
    Native,
    /// libtorch autograd on the CPU (feature `torch`).
    TorchCpu,
    /// libtorch autograd on a CUDA device (feature `torch`).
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
    /// Gradient implementation.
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
                            actions[(b * horizon + t) * n + k] = rollout.actions[t * len + b];
                            observations[(b * horizon + t) * n + k] = rollout.observations[t * len + b];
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

/// One LSTM acting in a batch of episodes: its sampled actions and
/// observations (step-major: entry `t · B + b`) and the recorded trace.
#[derive(Default)]
pub struct Rollout {
    /// The forward pass, for back-propagation.
    pub trace: Trace,
    /// Input rows of the tokens met.
    pub table: InputTable,
    /// Actions taken.
    pub actions: Vec<ViewAction>,
    /// Observations received.
    pub observations: Vec<Observation>,
    tokens: Vec<u32>,
    rngs: Vec<ChaCha8Rng>,
}

impl Rollout {
    /// Runs `lstm` as sensor position `sensor` over `episodes` of `seed`,
    /// the robot being in `state(b, t)` at step `t` of batch episode `b`.
    /// Draws from the sensor's own stream exactly as [`crate::episode::Sampler`] does.
    pub fn run(&mut self, model: &Model, lstm: &Lstm, sensor: usize, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) {
        let b = (episodes.end - episodes.start) as usize;
        let horizon = model.horizon();
        let id = model.sensors()[sensor].id as u64;
        let n_obs = model.observation_count();
        self.table.clear();
        self.trace.start(b, lstm.shape().hidden);
        self.actions.clear();
        self.observations.clear();
        self.rngs.clear();
        self.rngs.extend(episodes.map(|e| stream(seed, id, e)));
        self.tokens.clear();
        self.tokens.resize(b, START_TOKEN);
        for t in 0..horizon {
            let probs = self.trace.step(lstm, &mut self.table, &self.tokens);
            for k in 0..b {
                let p = &probs[k * ACTIONS..(k + 1) * ACTIONS];
                let p = [p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64];
                let rng = &mut self.rngs[k];
                let action = draw_action(&p, rng.random());
                let o = model.sample_observation(sensor, action, state(k, t), rng);
                self.actions.push(action);
                self.observations.push(o);
                self.tokens[k] = token(action, o, n_obs);
            }
        }
    }
}

/// Filters pool episode `e` with the pooled sensors plus `extra`
/// (sensor position and its rollout, in which `e` is batch episode `b`).
pub fn score(
    model: &Model,
    objective: Objective,
    pool: &Pool,
    e: usize,
    extra: &[(usize, &Rollout)],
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
            let i = t * r.trace.batch + b;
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
            let with: Vec<(usize, &Rollout)> = extra.iter().map(|e| e.0).zip(&rollouts).collect();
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
    for (i, (&a, p)) in rollout.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).enumerate() {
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

/// One candidate's training state: network, optimiser and reusable buffers.
pub struct CandidateTrainer<'a> {
    model: &'a Model,
    pool: &'a Pool,
    sensor: usize,
    config: TrainConfig,
    lstm: Lstm,
    adam: Adam,
    rollout: Rollout,
    work: BackwardWork,
    grad: Vec<f32>,
    filter: ForwardFilter<'a>,
    step: Vec<SensorObservation>,
    dlogits: Vec<f32>,
}

impl<'a> CandidateTrainer<'a> {
    /// A fresh network for the candidate at model position `sensor`, beside the pool's frozen sensors.
    pub fn new(model: &'a Model, pool: &'a Pool, sensor: usize, config: &TrainConfig, init_seed: u64) -> Self {
        let lstm = initial_network(model, config, sensor, init_seed);
        let n = lstm.parameters().len();
        CandidateTrainer {
            model,
            pool,
            sensor,
            config: *config,
            adam: Adam::new(n, config.learning_rate),
            lstm,
            rollout: Rollout::default(),
            work: BackwardWork::default(),
            grad: vec![0.0; n],
            filter: config.objective.filter(model),
            step: Vec::new(),
            dlogits: Vec::new(),
        }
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
        self.rollout.run(model, &self.lstm, self.sensor, pool.seed, pool.episode_index(first)..pool.episode_index(first + m), |b, t| pool.state(first + b, t));
        let h: Vec<f64> = (0..m)
            .map(|b| score(model, self.config.objective, pool, first + b, &[(self.sensor, &self.rollout)], b, &mut self.filter, &mut self.step).entropy_bits)
            .collect();
        let w = weights(self.config.estimator, &h);
        match self.config.backend {
            Backend::Native => {
                dlogits(&self.rollout, &w, &mut self.dlogits);
                self.grad.fill(0.0);
                self.lstm.backward(&self.rollout.trace, &self.rollout.table, &self.dlogits, &mut self.grad, &mut self.work);
            }
            #[cfg(feature = "torch")]
            Backend::TorchCpu | Backend::TorchCuda => {
                let device = if self.config.backend == Backend::TorchCuda { tch::Device::Cuda(0) } else { tch::Device::Cpu };
                let w: Vec<f32> = w.iter().map(|&x| x as f32).collect();
                self.grad = crate::torch_lstm::rollout_gradient(&self.lstm, &self.rollout, model.observation_count(), &w, device).1;
            }
            #[cfg(not(feature = "torch"))]
            Backend::TorchCpu | Backend::TorchCuda => unreachable!("Backend::check refuses torch backends without the feature"),
        }
        self.adam.step(self.lstm.parameters_mut(), &self.grad);
        h.iter().sum::<f64>() / m as f64
    }

    /// The network as trained so far.
    pub fn network(&self) -> &Lstm {
        &self.lstm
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
    Trained { lstm: trainer.lstm, curve, ms_per_iteration: median(&mut times) }
}

/// Independent policy gradient (the paper's IPG baseline): all `sensors`
/// train at once, each on its own log-probability term, against the joint
/// `H(Z | y)`. `robot` is a pool without sensors holding at least
/// `iterations · samples` episodes.
pub fn train_independent(model: &Model, robot: &Pool, sensors: &[usize], config: &TrainConfig, init_seed: u64, progress: &(dyn Fn() + Sync)) -> Vec<Trained> {
    let m = config.samples;
    assert!(robot.len() >= config.iterations * m && robot.sensors().is_empty());
    let mut nets: Vec<Lstm> = sensors.iter().map(|&s| initial_network(model, config, s, init_seed)).collect();
    let mut adams: Vec<Adam> = nets.iter().map(|n| Adam::new(n.parameters().len(), config.learning_rate)).collect();
    let mut rollouts: Vec<Rollout> = sensors.iter().map(|_| Rollout::default()).collect();
    let mut work = BackwardWork::default();
    let mut grad = vec![0.0f32; nets[0].parameters().len()];
    let (mut filter, mut step, mut dl) = (config.objective.filter(model), Vec::new(), Vec::new());
    let mut curve = Vec::with_capacity(config.iterations);
    let mut times = Vec::with_capacity(config.iterations);
    for it in 0..config.iterations {
        let started = Instant::now();
        let first = it * m;
        let episodes = robot.episode_index(first)..robot.episode_index(first + m);
        for ((r, net), &s) in rollouts.iter_mut().zip(&nets).zip(sensors) {
            r.run(model, net, s, robot.seed, episodes.clone(), |b, t| robot.state(first + b, t));
        }
        let with: Vec<(usize, &Rollout)> = sensors.iter().copied().zip(rollouts.iter()).collect();
        let h: Vec<f64> = (0..m).map(|b| score(model, config.objective, robot, first + b, &with, b, &mut filter, &mut step).entropy_bits).collect();
        curve.push(h.iter().sum::<f64>() / m as f64);
        let w = weights(config.estimator, &h);
        for ((net, adam), r) in nets.iter_mut().zip(&mut adams).zip(&rollouts) {
            dlogits(r, &w, &mut dl);
            grad.fill(0.0);
            net.backward(&r.trace, &r.table, &dl, &mut grad, &mut work);
            adam.step(net.parameters_mut(), &grad);
        }
        times.push(started.elapsed().as_secs_f64() * 1e3);
        progress();
    }
    let ms = median(&mut times);
    nets.into_iter().map(|lstm| Trained { lstm, curve: curve.clone(), ms_per_iteration: ms }).collect()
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
    use crate::episode::{Episode, Participant, Sampler};
    use crate::evaluate::score_episode;
    use crate::lstm::FrozenLstm;
    use shared::scenario::builtin;

    #[test]
    fn pool_and_rollout_match_the_single_episode_sampler() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let config = TrainConfig { embedding: 16, hidden: 8, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
        let (a, b) = (initial_network(&model, &config, 2, 1), initial_network(&model, &config, 4, 1));
        let pool = Pool::generate(&model, 9, &[(2, &a)], 10, 300);
        let outcomes = evaluate_on_pool(&model, Objective::Type, &pool, &[(4, &b)]);
        let (fa, fb) = (FrozenLstm::new(a), FrozenLstm::new(b));
        let participants = [Participant { sensor: 2, policy: &fa }, Participant { sensor: 4, policy: &fb }];
        let mut sampler = Sampler::default();
        let mut episode = Episode::default();
        let mut filter = Objective::Type.filter(&model);
        let mut buf = Vec::new();
        for (e, o) in outcomes.iter().enumerate() {
            sampler.sample_into(&model, &participants, 9, 10 + e as u64, &mut episode);
            for t in 0..model.horizon() {
                assert_eq!(pool.state(e, t), episode.states[t]);
                let (acts, obs) = pool.record(e, t);
                assert_eq!((acts[0], obs[0]), (episode.actions[t * 2], episode.observations[t * 2]));
            }
            assert_eq!(*o, score_episode(&model, &participants, &episode, Objective::Type, &mut filter, &mut buf).unwrap());
        }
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
