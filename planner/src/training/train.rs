//! Training LSTM sensing policies with the paper's entropy policy gradient.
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
//! The pieces below both backends live in [`crate::training::rollout`] (batches of
//! episodes) and [`crate::training::learner`] (the [`Learner`] trait and the native
//! learner); this module picks a backend ([`learner`]) and runs the loops.

use std::time::Instant;

use rand::Rng;
use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::world::{derive_seed, stream, Objective, SeedPurpose};
use shared::ViewAction;

use crate::training::learner::{Direction, Learner, NativeLearner};
use crate::training::lstm::{Lstm, LstmShape, TokenMap};
use crate::policy::myopic::{Lookahead, Myopic};
use crate::policy::{SensingPolicy, Smoothed};
use crate::training::rollout::{teach, teach_myopic, teach_on_team_belief, Branch, Episodes, Pool, Record, Rollout, Scorer};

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
    /// All views at one step: each episode is played again from one step `τ` drawn uniformly, once with
    /// each other view forced at `τ` (the same robot, frozen sensors and random streams; the policy
    /// before and after `τ` unchanged), and its term is `T · Σ_a ∇π(a | h_τ) · H(Z | y^{(a)})` (with
    /// `K =` [`TrainConfig::branch_steps`] distinct steps, each `(T / K) · …`). Unbiased
    /// by the policy-gradient theorem (each `H(Z | y^{(a)})` samples `Q(h_τ, a)`), it compares views on
    /// common random numbers instead of through the likelihood ratio of the one drawn, which carries
    /// nearly no signal once a policy is nearly deterministic. Each iteration plays `4 M` episodes.
    Counterfactual,
}

impl Estimator {
    /// Every estimator.
    pub const ALL: [Estimator; 4] = [Estimator::Paper, Estimator::Baseline, Estimator::Stepwise, Estimator::Counterfactual];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Paper => "paper",
            Estimator::Baseline => "baseline",
            Estimator::Stepwise => "stepwise",
            Estimator::Counterfactual => "counterfactual",
        }
    }
}

/// Which policy the warm start imitates ([`TrainConfig::imitate_myopic`]), each for the training's
/// objective ([`Myopic::for_objective`], [`Lookahead::for_objective`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Teacher {
    /// [`Myopic`]: one-step information gain on the sensor's own history.
    #[default]
    Myopic,
    /// [`Lookahead`]: two-step information gain on the sensor's own history (about six times the
    /// myopic policy's cost per step; for worlds of paper size).
    Lookahead,
    /// [`Lookahead`] three steps ahead (about fifteen times the two-step cost per step).
    #[serde(rename = "lookahead:3")]
    LookaheadThree,
    /// The myopic policy on the team's belief (`crate::training::rollout::teach_on_team_belief`): in each round
    /// the candidate imitates, from its own history, the views it would take if it also saw the frozen
    /// sensors' records, on the round's training episodes. Alone (round 1) it is [`Teacher::Myopic`].
    Team,
}

impl Teacher {
    /// Every teacher.
    pub const ALL: [Teacher; 4] = [Teacher::Myopic, Teacher::Lookahead, Teacher::LookaheadThree, Teacher::Team];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Teacher::Myopic => "myopic",
            Teacher::Lookahead => "lookahead",
            Teacher::LookaheadThree => "lookahead:3",
            Teacher::Team => "team",
        }
    }

    fn is_default(&self) -> bool {
        *self == Teacher::default()
    }
}

/// Imitation iterations of the gradient training's warm start ([`Training::Gradient`]).
pub const DEFAULT_IMITATION: usize = 300;

/// The share of the myopic teacher's probability the gradient training's warm start spreads evenly
/// over the views (`imas2 plan --imitation-smoothing`): against no smoothing, on the four paper
/// scenarios at 5 of 9 (paired, 8000 episodes) a tie on paper-stoch-large and 0.0011 to 0.0125 bits
/// lower on the other three; on `tiny` it stops the collapses onto a fixed view
/// (docs/results/policy-quality.md).
pub const DEFAULT_IMITATION_SMOOTHING: f64 = 0.1;

/// Imitation iterations of [`Training::Imitation`], whichever its teacher (at generated sites 1000
/// gave up 0.0002–0.0023 bits in every plan measured, for two fifths of the time:
/// docs/results/policy-quality.md).
pub const LONG_IMITATION: usize = 3000;

/// The largest model (states) whose default training imitates the two-step lookahead policy, and
/// whose network has the paper's width ([`default_hidden`]): every paper world is below it, the
/// generated sites above. There the lookahead teacher would label each candidate's
/// `LONG_IMITATION · M` episodes at about 12 ms each at 100×100, an hour of CPU per candidate,
/// where the batched myopic teacher takes minutes; and the lookahead policy was only 0.0003–0.0026
/// bits below the myopic one there (docs/results/policy-quality.md).
pub const LOOKAHEAD_MAX_STATES: usize = 1000;

/// The LSTM's hidden width on models of at most [`LOOKAHEAD_MAX_STATES`] states: the paper's.
pub const PAPER_HIDDEN: usize = 64;

/// The LSTM's hidden width on larger models: at generated 40×40 and 100×100 buildings a `stepwise`
/// iteration at this width cost about 0.6–0.7 times one at the paper's, and the plans' policies were
/// as good, paired on fresh episodes (docs/results/policy-quality.md, "The site's width").
pub const SITE_HIDDEN: usize = 32;

/// The hidden width a training of a model of `states` states has unless given (`imas2 plan --hidden`).
///
/// A key design decision is that it depends on the model's size, as [`Training::Auto`] does. On the
/// paper's worlds the width is the paper's. At site scale the network's three recurrent products per
/// step and episode (`4 · hidden²` multiply-adds each) were more than half of a policy-gradient
/// iteration at 40×40 and ran at the core's peak, so only a narrower network makes it cheaper; a
/// sensor there sees null or one of at most a few dozen cells, and the narrower network trained
/// policies as good, paired on fresh episodes (docs/results/policy-quality.md).
pub fn default_hidden(states: usize) -> usize {
    if states <= LOOKAHEAD_MAX_STATES {
        PAPER_HIDDEN
    } else {
        SITE_HIDDEN
    }
}

/// How a plan trains each candidate when the options that make it up are not given (`imas2 plan
/// --training`). Each of `--teacher`, `--imitate-myopic`, `--imitation-smoothing` and `--iterations`
/// given on its own replaces that one value.
///
/// A key design decision is that the imitation's teacher depends on the model's size. On the paper's
/// worlds the long imitation of the two-step lookahead policy is the measured best
/// (docs/results/policy-quality.md: better than the gradient training in six of nine plan pairs, never
/// worse, at two to five times its wall time), but that teacher costs `4 · (1 + |view|)` myopic
/// decisions per step, which at site scale would take days; there the same imitation of the myopic
/// policy is the measured best (at a 100×100 building below the gradient training at every seed of
/// one and two sensors, level with or below the myopic policy it imitates).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Training {
    /// The measured best for the model: today [`Training::Imitation`] at every size and for either
    /// objective (its teacher the objective's own: for the trajectory objective the type's lookahead
    /// teacher stopped its students 0.024 bits above tiny's sensor 2 optimum, the trajectory's reaches it).
    #[default]
    Auto,
    /// The policy gradient (1000 iterations) after a warm start of [`DEFAULT_IMITATION`] iterations
    /// imitating the myopic policy, smoothed by [`DEFAULT_IMITATION_SMOOTHING`].
    Gradient,
    /// [`LONG_IMITATION`] iterations imitating, unsmoothed, the two-step lookahead policy on
    /// models of at most [`LOOKAHEAD_MAX_STATES`] states and the myopic policy on larger ones, then a
    /// single policy-gradient iteration (the least a plan takes): every trained policy measured so
    /// far is, within the noise, its teacher or better, and after this imitation the policy gradient
    /// at the default rate makes it worse.
    Imitation,
}

/// The values [`Training`] gives to the options of a training not given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainingDefaults {
    /// [`TrainConfig::teacher`].
    pub teacher: Teacher,
    /// [`TrainConfig::imitate_myopic`].
    pub imitate_myopic: usize,
    /// [`TrainConfig::imitation_smoothing`].
    pub imitation_smoothing: f64,
    /// [`TrainConfig::iterations`].
    pub iterations: usize,
    /// Passes of refinement after the greedy rounds (`imas2 plan --refine`; [`IMITATION_REFINE`]
    /// under [`Training::Imitation`], none under [`Training::Gradient`], whose step is a whole
    /// candidate's training).
    pub refine: usize,
    /// Candidates each round trains (`imas2 plan --shortlist`; [`SITE_SHORTLIST`] above
    /// [`LOOKAHEAD_MAX_STATES`] states under the imitation recipe; `None`: every remaining one, as the
    /// paper, at paper size and under [`Training::Gradient`]).
    pub shortlist: Option<usize>,
}

/// Refinement passes of [`Training::Imitation`], where a step is one policy-gradient iteration: with a
/// step kept only when two paired s.e. better, one pass changed one plan of five on the paper's worlds
/// and lowered it by 0.0016 bits (26 paired s.e. on 200,000 fresh episodes) and left the other four
/// as they were, in seconds (docs/results/policy-quality.md).
pub const IMITATION_REFINE: usize = 1;

/// Candidates a round of a site plan trains by default: those whose untrained myopic policy scores
/// best beside the frozen sensors ([`crate::selection::round::shortlist`]). At a site the imitation recipe's
/// policies end level with the myopic policy they imitate, so the screen ranks the candidates about as
/// training would, at a hundredth of the cost: in the measured site plans with a shortlist of 4 or 6 the
/// selection and the policies were those of the plan without it, and each round's winner was first in
/// its screen (docs/results/schedules.md, "Shortlists"). Eight keeps a margin above those.
pub const SITE_SHORTLIST: usize = 8;

impl Training {
    /// Every training.
    pub const ALL: [Training; 3] = [Training::Auto, Training::Gradient, Training::Imitation];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Training::Auto => "auto",
            Training::Gradient => "gradient",
            Training::Imitation => "imitation",
        }
    }

    /// Its values for a model of `states` states, for either objective: the teacher it names is the
    /// training's objective's ([`Teacher`]).
    pub fn defaults(self, states: usize) -> TrainingDefaults {
        match self {
            Training::Auto | Training::Imitation => {
                let site = states > LOOKAHEAD_MAX_STATES;
                let teacher = if site { Teacher::Myopic } else { Teacher::Lookahead };
                let shortlist = site.then_some(SITE_SHORTLIST);
                TrainingDefaults { teacher, imitate_myopic: LONG_IMITATION, imitation_smoothing: 0.0, iterations: 1, refine: IMITATION_REFINE, shortlist }
            }
            Training::Gradient => TrainingDefaults { teacher: Teacher::Myopic, imitate_myopic: DEFAULT_IMITATION, imitation_smoothing: DEFAULT_IMITATION_SMOOTHING, iterations: 1000, refine: 0, shortlist: None },
        }
    }
}

/// Which implementation of the LSTM trains the policies (see [`Learner`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The hand-written LSTM and BPTT of [`crate::training::lstm`].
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
                crate::training::torch_lstm::load_cuda().map_err(|e| format!("--device cuda: {e}"))?;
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
    /// Iterations of supervised imitation of the myopic policy (`crate::policy::myopic`) before the policy
    /// gradient, each on `samples` episodes of its own; 0: start from the random initial network.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub imitate_myopic: usize,
    /// After a warm start, keep the imitated network instead of the policy gradient's result when it
    /// scores better on the evaluation episodes (`imas2 plan --keep-warm-start`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_warm_start: bool,
    /// [`Estimator::Counterfactual`]: the distinct steps of each episode it plays every other view at
    /// (`imas2 plan --branch-steps`); each costs three more episodes per episode.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub branch_steps: usize,
    /// Adam learning rate of the imitation; `None`: [`learning_rate`](Self::learning_rate)
    /// (`imas2 plan --imitation-learning-rate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imitation_learning_rate: Option<f32>,
    /// The share of the imitated policy's probability spread evenly over the views
    /// ([`crate::policy::Smoothed`]; `imas2 plan --imitation-smoothing`); 0: the myopic policy itself.
    #[serde(default, skip_serializing_if = "is_zero_f64")]
    pub imitation_smoothing: f64,
    /// The policy the warm start imitates (`imas2 plan --teacher`).
    #[serde(default, skip_serializing_if = "Teacher::is_default")]
    pub teacher: Teacher,
}

fn is_zero_f64(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn one() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

impl TrainConfig {
    /// The paper's settings: N = 1000, M = 100, lr = 0.001, widths 64.
    pub fn paper(objective: Objective, estimator: Estimator) -> TrainConfig {
        TrainConfig { iterations: 1000, samples: 100, learning_rate: 1e-3, estimator, objective, embedding: 64, hidden: PAPER_HIDDEN, backend: Backend::Native, imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Teacher::Myopic }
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
        if let Some(rate) = self.imitation_learning_rate.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(format!("--imitation-learning-rate: {rate} is not a positive number"));
        }
        if !(0.0..=1.0).contains(&self.imitation_smoothing) {
            return Err(format!("--imitation-smoothing: {} is not a share between 0 and 1", self.imitation_smoothing));
        }
        if self.branch_steps == 0 {
            return Err("--branch-steps must be at least 1".into());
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

/// What an estimator records while scoring a batch, beside the final objectives.
#[derive(Default)]
struct Tracks {
    /// `before[b · T + t]`: the objective of the filter before step `t`'s observations
    /// ([`Estimator::Stepwise`]).
    before: Vec<f64>,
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
fn direction(estimator: Estimator, h: &[f64], tracks: &Tracks, steps: usize) -> Direction {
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
fn estimate(config: &TrainConfig, model: &Model, pool: &Pool, first: usize, sensor: usize, learner: &dyn Learner, scorer: &mut Scorer<'_>, tracks: &mut Tracks) -> (Vec<f64>, Direction) {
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
    warm_start(model, config, sensor, init_seed, false).0
}

/// At most this many points of a warm start's curve besides its first ([`warm_start`]).
pub const WARM_START_CURVE_POINTS: usize = 25;

/// The episodes each point of a warm start's curve is measured on ([`warm_start`]): its standard error
/// about 0.02–0.03 bits on the paper's worlds. The curve's 26 points cost up to a tenth of a site warm
/// start: at 40×40, T 40, 5,200 episodes of one sensor take 0.33 s (uniform policy, one thread), one
/// candidate's plan with its 300-iteration warm start 5.4 s.
pub const WARM_START_CURVE_EPISODES: usize = 200;

/// [`starting_network`], and with `traced` the warm start's curve: `(iteration, bits)`, the objective of
/// the network under imitation acting alone, on one batch of [`WARM_START_CURVE_EPISODES`] fresh episodes (the same
/// batch at every point, so that the curve shows what the imitation changed and not the batches), before
/// the first iteration, every `⌈iterations / WARM_START_CURVE_POINTS⌉` iterations and after the last.
/// Empty without a warm start or without `traced`. Tracing reads the network and changes nothing of it.
pub fn warm_start(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64, traced: bool) -> (Lstm, Vec<(usize, f64)>) {
    let lstm = initial_network(model, config, sensor, init_seed);
    if config.imitate_myopic == 0 {
        return (lstm, Vec::new());
    }
    let batch = traced.then(|| Pool::generate(model, derive_seed(init_seed, SeedPurpose::Imitation, 1), &[], 0, WARM_START_CURVE_EPISODES));
    let objective = |lstm: &Lstm| {
        let outcomes = crate::training::rollout::evaluate_on_pool(model, config.objective, batch.as_ref().expect("traced"), &[(sensor, lstm)]);
        outcomes.iter().map(|o| o.entropy_bits).sum::<f64>() / outcomes.len() as f64
    };
    let trace: Option<&dyn Fn(&Lstm) -> f64> = if traced { Some(&objective) } else { None };
    let m = config.samples;
    let robot = Episodes::new(model, derive_seed(init_seed, SeedPurpose::Imitation, 0), &[], config.imitate_myopic * m, m);
    if matches!(config.teacher, Teacher::Myopic | Teacher::Team) && model.state_count() > LOOKAHEAD_MAX_STATES {
        // On site-scale models the myopic teacher keeps every episode's belief in batched filters, in
        // about a fifth of the time, and draws evenly among tied views (which the per-episode policy
        // breaks by its rounding; its students were worse in BENCHMARKS.md's comparison). Smaller
        // models keep the per-episode policy, and their plans their bits.
        return imitate_records(lstm, config, config.imitate_myopic, trace, |it| {
            let batch = robot.batch(it * m, m);
            let first = batch.first;
            teach_myopic(model, sensor, config.objective, config.imitation_smoothing, batch.seed(), batch.episode_index(first)..batch.episode_index(first + m), |b, t| batch.state(first + b, t))
        });
    }
    // Only the teacher imitated is built.
    let teacher: Box<dyn SensingPolicy> = match config.teacher {
        Teacher::Myopic | Teacher::Team => Box::new(Myopic::for_objective(model, sensor, config.objective)),
        Teacher::Lookahead => Box::new(Lookahead::for_objective(model, sensor, 2, config.objective)),
        Teacher::LookaheadThree => Box::new(Lookahead::for_objective(model, sensor, 3, config.objective)),
    };
    let teacher = Smoothed::new(teacher.as_ref(), config.imitation_smoothing);
    imitate_records(lstm, config, config.imitate_myopic, trace, |it| {
        let batch = robot.batch(it * m, m);
        let first = batch.first;
        teach(model, &teacher, sensor, batch.seed(), batch.episode_index(first)..batch.episode_index(first + m), |b, t| batch.state(first + b, t))
    })
}

/// [`starting_network`] for a candidate beside the frozen sensors of `episodes`: with [`Teacher::Team`] and
/// frozen sensors, the initial network imitates the myopic policy on the team's belief on the first
/// episodes (as many of `config.imitate_myopic` iterations as there are); otherwise
/// [`starting_network`] itself.
pub fn starting_network_beside(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64, episodes: &Episodes<'_>) -> Lstm {
    if config.teacher != Teacher::Team || config.imitate_myopic == 0 || episodes.sensors().is_empty() {
        return starting_network(model, config, sensor, init_seed);
    }
    let m = config.samples;
    let iterations = config.imitate_myopic.min(episodes.len() / m);
    imitate_records(initial_network(model, config, sensor, init_seed), config, iterations, None, |it| {
        let batch = episodes.batch(it * m, m);
        teach_on_team_belief(model, sensor, config.objective, config.imitation_smoothing, &batch, batch.first, m)
    })
    .0
}

/// Behaviour cloning (maximising the log-likelihood of a teacher's actions) on the teacher's records `record(0)`, `record(1)`, … (one batch of
/// `config.samples` episodes per optimiser step, `iterations` steps); with `trace`, its value of the
/// network at the points [`warm_start`] names.
fn imitate_records(lstm: Lstm, config: &TrainConfig, iterations: usize, trace: Option<&dyn Fn(&Lstm) -> f64>, mut record: impl FnMut(usize) -> Record) -> (Lstm, Vec<(usize, f64)>) {
    let mut learner = learner(lstm, config, config.imitation_learning_rate.unwrap_or(config.learning_rate));
    let stride = iterations.div_ceil(WARM_START_CURVE_POINTS).max(1);
    let mut curve = Vec::new();
    let mut w = None;
    for it in 0..iterations {
        if let Some(trace) = trace.filter(|_| it % stride == 0) {
            curve.push((it, trace(&learner.network())));
        }
        let record = record(it);
        // Descending on −mean log-likelihood per episode; every batch has the same size, so one direction.
        let w = w.get_or_insert_with(|| Direction::sampled(vec![-1.0 / record.batch as f64; record.actions.len()]));
        learner.replay(&record);
        learner.descend(w);
    }
    let lstm = learner.network();
    if let Some(trace) = trace {
        curve.push((iterations, trace(&lstm)));
    }
    (lstm, curve)
}
/// A learner for `lstm` in `config`'s backend, with Adam at `learning_rate`.
///
/// # Panics
/// If the backend is a torch one and this build lacks the `torch` feature
/// (callers check with [`Backend::check`] first).
pub fn learner(lstm: Lstm, config: &TrainConfig, learning_rate: f32) -> Box<dyn Learner + Send> {
    match config.backend {
        Backend::Native => Box::new(NativeLearner::new(lstm, learning_rate)),
        #[cfg(feature = "torch")]
        Backend::TorchCpu => Box::new(crate::training::torch_lstm::TorchLearner::new(&lstm, learning_rate, tch::Device::Cpu)),
        #[cfg(feature = "torch")]
        Backend::TorchCuda => Box::new(crate::training::torch_lstm::TorchLearner::new(&lstm, learning_rate, tch::Device::Cuda(0))),
        #[cfg(not(feature = "torch"))]
        Backend::TorchCpu | Backend::TorchCuda => panic!("{}", Backend::check(config.backend).unwrap_err()),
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

    /// `auto` is the imitation at every size, whose teacher is the lookahead policy up to the
    /// lookahead comparison's limit and the myopic one above it, where its plans shortlist
    /// [`SITE_SHORTLIST`] candidates a round, at the boundary too; the gradient training does not depend
    /// on the model.
    #[test]
    fn the_imitations_teacher_and_shortlist_switch_at_the_lookahead_limit() {
        let imitation = |teacher, shortlist| TrainingDefaults { teacher, imitate_myopic: LONG_IMITATION, imitation_smoothing: 0.0, iterations: 1, refine: IMITATION_REFINE, shortlist };
        let gradient = TrainingDefaults { teacher: Teacher::Myopic, imitate_myopic: DEFAULT_IMITATION, imitation_smoothing: DEFAULT_IMITATION_SMOOTHING, iterations: 1000, refine: 0, shortlist: None };
        for training in [Training::Auto, Training::Imitation] {
            assert_eq!(training.defaults(1), imitation(Teacher::Lookahead, None));
            assert_eq!(training.defaults(LOOKAHEAD_MAX_STATES), imitation(Teacher::Lookahead, None));
            assert_eq!(training.defaults(LOOKAHEAD_MAX_STATES + 1), imitation(Teacher::Myopic, Some(SITE_SHORTLIST)));
            assert_eq!(training.defaults(100_000), imitation(Teacher::Myopic, Some(SITE_SHORTLIST)));
        }
        for states in [1, LOOKAHEAD_MAX_STATES + 1, 100_000] {
            assert_eq!(Training::Gradient.defaults(states), gradient);
        }
    }

    /// The paper's width up to the same limit, whatever the training, and the site's above it.
    #[test]
    fn the_default_width_is_the_papers_up_to_the_lookahead_limit() {
        assert_eq!((default_hidden(1), default_hidden(LOOKAHEAD_MAX_STATES)), (PAPER_HIDDEN, PAPER_HIDDEN));
        assert_eq!((default_hidden(LOOKAHEAD_MAX_STATES + 1), default_hidden(120_000)), (SITE_HIDDEN, SITE_HIDDEN));
        assert_eq!(TrainConfig::paper(Objective::Type, Estimator::Paper).hidden, PAPER_HIDDEN);
    }

    /// The warm start's curve reads the network under imitation without changing it, at the points
    /// `warm_start` names: its first is the initial network's objective on the batch, its last the
    /// returned network's.
    #[test]
    fn tracing_the_warm_start_changes_nothing_of_it() {
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        for (imitate_myopic, points) in [(7, (0..7).chain([7]).collect::<Vec<usize>>()), (60, (0..60).step_by(3).chain([60]).collect())] {
            let config = TrainConfig { imitate_myopic, samples: 6, embedding: 8, hidden: 8, imitation_learning_rate: Some(0.05), ..TrainConfig::paper(Objective::Type, Estimator::Stepwise) };
            let (traced, curve) = warm_start(&model, &config, 1, 9, true);
            let (plain, none) = warm_start(&model, &config, 1, 9, false);
            assert!(traced == plain && none.is_empty(), "tracing changed the warm start");
            assert_eq!(curve.iter().map(|p| p.0).collect::<Vec<_>>(), points);
            let batch = Pool::generate(&model, derive_seed(9, SeedPurpose::Imitation, 1), &[], 0, WARM_START_CURVE_EPISODES);
            let objective = |lstm: &Lstm| crate::training::rollout::evaluate_on_pool(&model, Objective::Type, &batch, &[(1, lstm)]).iter().map(|o| o.entropy_bits).sum::<f64>() / WARM_START_CURVE_EPISODES as f64;
            assert_eq!(curve[0].1, objective(&initial_network(&model, &config, 1, 9)));
            assert_eq!(curve.last().unwrap().1, objective(&plain));
            assert!(curve.iter().any(|p| p.1 != curve[0].1), "the imitation moved the network: {curve:?}");
        }
    }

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
