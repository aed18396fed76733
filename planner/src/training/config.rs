//! A training's settings ([`TrainConfig`]): the estimator, the teacher a warm start imitates, the
//! backend, and the defaults `--training auto` resolves to by model size ([`Training`]).
//!
//! Not for the training itself (`crate::training::train`).

use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::world::Objective;

use crate::policy::names;
use crate::policy::named::{PolicyNameError, PolicySpec};
use crate::training::learner::{Learner, NativeLearner};
use crate::training::lstm::{Lstm, LstmShape, TokenMap};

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
/// objective ([`Myopic::for_objective`](crate::policy::myopic::Myopic::for_objective), [`Lookahead::for_objective`](crate::policy::myopic::Lookahead::for_objective)).
///
/// Files and the command line name it as the policy it imitates is named ([`crate::policy::named`]),
/// or `team`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Teacher {
    /// [`Myopic`](crate::policy::myopic::Myopic): one-step information gain on the sensor's own history.
    #[default]
    Myopic,
    /// [`Lookahead`](crate::policy::myopic::Lookahead): two-step information gain on the sensor's own history (about six times the
    /// myopic policy's cost per step; for worlds of paper size).
    Lookahead,
    /// [`Lookahead`](crate::policy::myopic::Lookahead) three steps ahead (about fifteen times the two-step cost per step).
    LookaheadThree,
    /// The myopic policy on the team's belief (`crate::training::teach::teach_on_team_belief`): in each round
    /// the candidate imitates, from its own history, the views it would take if it also saw the frozen
    /// sensors' records, on the round's training episodes. Alone (round 1) it is [`Teacher::Myopic`].
    Team,
}

impl Teacher {
    /// Every teacher.
    pub const ALL: [Teacher; 4] = [Teacher::Myopic, Teacher::Lookahead, Teacher::LookaheadThree, Teacher::Team];

    /// The name in files and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Teacher::Myopic => names::MYOPIC,
            Teacher::Lookahead => names::LOOKAHEAD,
            Teacher::LookaheadThree => LOOKAHEAD_THREE,
            Teacher::Team => "team",
        }
    }

    /// The policy it imitates, where that is one policy (not [`Teacher::Team`], whose views come from
    /// the team's belief).
    pub fn policy(self) -> Option<PolicySpec> {
        match self {
            Teacher::Myopic => Some(PolicySpec::Myopic),
            Teacher::Lookahead => Some(PolicySpec::Lookahead { depth: 2 }),
            Teacher::LookaheadThree => Some(PolicySpec::Lookahead { depth: 3 }),
            Teacher::Team => None,
        }
    }

    fn is_default(&self) -> bool {
        *self == Teacher::default()
    }
}

/// [`Teacher::LookaheadThree`]'s name: the three-step lookahead's, which [`crate::policy::named`]
/// reads (a `&'static str`, as a choice of the command line is).
const LOOKAHEAD_THREE: &str = "lookahead:3";

impl std::str::FromStr for Teacher {
    type Err = PolicyNameError;
    /// Exactly a teacher's [`name`](Teacher::name).
    fn from_str(s: &str) -> Result<Teacher, PolicyNameError> {
        Teacher::ALL.into_iter().find(|t| t.name() == s).ok_or_else(|| PolicyNameError::Teacher { name: s.into(), expected: Teacher::ALL.map(|t| format!("`{}`", t.name())).join(", ") })
    }
}

/// Every teacher's name, in [`Teacher::ALL`]'s order (a variant's index in a file's format).
const TEACHER_NAMES: [&str; Teacher::ALL.len()] = {
    let mut names = [""; Teacher::ALL.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = Teacher::ALL[i].name();
        i += 1;
    }
    names
};

/// A teacher is written as a unit variant named by [`Teacher::name`], as a derived enum would be.
impl Serialize for Teacher {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let index = Teacher::ALL.iter().position(|t| t == self).expect("every teacher is in ALL");
        s.serialize_unit_variant("Teacher", index as u32, self.name())
    }
}

/// A teacher is read as a unit variant whose name [`Teacher::from_str`](std::str::FromStr) reads,
/// so that a file's unknown teacher is refused as a derived enum's unknown variant is, where it stands.
impl<'de> Deserialize<'de> for Teacher {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Teacher, D::Error> {
        struct Name(Teacher);
        impl<'de> Deserialize<'de> for Name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Name, D::Error> {
                struct Read;
                impl serde::de::Visitor<'_> for Read {
                    type Value = Name;
                    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                        f.write_str("variant identifier")
                    }
                    fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Name, E> {
                        s.parse().map(Name).map_err(E::custom)
                    }
                }
                d.deserialize_identifier(Read)
            }
        }
        struct Unit;
        impl<'de> serde::de::Visitor<'de> for Unit {
            type Value = Teacher;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("enum Teacher")
            }
            fn visit_enum<A: serde::de::EnumAccess<'de>>(self, data: A) -> Result<Teacher, A::Error> {
                let (Name(teacher), variant) = data.variant()?;
                serde::de::VariantAccess::unit_variant(variant)?;
                Ok(teacher)
            }
        }
        d.deserialize_enum("Teacher", &TEACHER_NAMES, Unit)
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

/// Imitation iterations of [`Training::Imitation`] for the trajectory objective on models of at most
/// [`LOOKAHEAD_MAX_STATES`] states. After [`LONG_IMITATION`] the students of its lookahead teacher,
/// which acts on the belief over the robot's whole path, had not caught up with it: on
/// paper-stoch-large and paper-det-large at 5 of 9 they ended 0.013 and 0.006 bits above the teacher
/// (3.6 and 3.3 paired s.e.), and twice as many iterations lowered those plans to the teacher's level
/// without changing the small worlds' (docs/results/policy-quality.md, "The trajectory objective").
pub const TRAJECTORY_IMITATION: usize = 6000;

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
    /// [`LONG_IMITATION`] iterations ([`TRAJECTORY_IMITATION`] for the trajectory objective at paper
    /// size) imitating, unsmoothed, the two-step lookahead policy on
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

    /// Its values for `objective` on a model of `states` states: the teacher it names is the
    /// objective's own ([`Teacher`]), and the imitation of the trajectory objective's lookahead teacher
    /// is longer ([`TRAJECTORY_IMITATION`]).
    pub fn defaults(self, states: usize, objective: Objective) -> TrainingDefaults {
        match self {
            Training::Auto | Training::Imitation => {
                let site = states > LOOKAHEAD_MAX_STATES;
                let teacher = if site { Teacher::Myopic } else { Teacher::Lookahead };
                let shortlist = site.then_some(SITE_SHORTLIST);
                let imitate_myopic = match (site, objective) {
                    (false, Objective::Trajectory) => TRAJECTORY_IMITATION,
                    (false, Objective::Type) | (true, _) => LONG_IMITATION,
                };
                TrainingDefaults { teacher, imitate_myopic, imitation_smoothing: 0.0, iterations: 1, refine: IMITATION_REFINE, shortlist }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `auto` is the imitation at every size, whose teacher is the lookahead policy up to the
    /// lookahead comparison's limit and the myopic one above it, where its plans shortlist
    /// [`SITE_SHORTLIST`] candidates a round, at the boundary too; the gradient training does not depend
    /// on the model.
    #[test]
    fn the_imitations_teacher_and_shortlist_switch_at_the_lookahead_limit() {
        let imitation = |teacher, imitate_myopic, shortlist| TrainingDefaults { teacher, imitate_myopic, imitation_smoothing: 0.0, iterations: 1, refine: IMITATION_REFINE, shortlist };
        let gradient = TrainingDefaults { teacher: Teacher::Myopic, imitate_myopic: DEFAULT_IMITATION, imitation_smoothing: DEFAULT_IMITATION_SMOOTHING, iterations: 1000, refine: 0, shortlist: None };
        for training in [Training::Auto, Training::Imitation] {
            for objective in Objective::ALL {
                // The trajectory objective's longer imitation is its lookahead teacher's.
                let paper_imitation = if objective == Objective::Trajectory { TRAJECTORY_IMITATION } else { LONG_IMITATION };
                assert_eq!(training.defaults(1, objective), imitation(Teacher::Lookahead, paper_imitation, None));
                assert_eq!(training.defaults(LOOKAHEAD_MAX_STATES, objective), imitation(Teacher::Lookahead, paper_imitation, None));
                assert_eq!(training.defaults(LOOKAHEAD_MAX_STATES + 1, objective), imitation(Teacher::Myopic, LONG_IMITATION, Some(SITE_SHORTLIST)));
                assert_eq!(training.defaults(100_000, objective), imitation(Teacher::Myopic, LONG_IMITATION, Some(SITE_SHORTLIST)));
            }
        }
        for (states, objective) in [1, LOOKAHEAD_MAX_STATES + 1, 100_000].into_iter().flat_map(|s| Objective::ALL.map(|o| (s, o))) {
            assert_eq!(Training::Gradient.defaults(states, objective), gradient);
        }
    }

    /// Every teacher's name is that of the policy it imitates, read back by the policies' reader, and
    /// reads back as the teacher, in a file too; any other name is refused as the file's unknown value.
    #[test]
    fn teachers_are_named_as_their_policies() {
        for teacher in Teacher::ALL {
            assert_eq!(teacher.name().parse(), Ok(teacher));
            assert_eq!(serde_json::from_str::<Teacher>(&serde_json::to_string(&teacher).unwrap()).unwrap(), teacher);
            if let Some(policy) = teacher.policy() {
                assert_eq!((teacher.name().parse::<PolicySpec>(), policy.to_string()), (Ok(policy), teacher.name().to_string()));
            }
        }
        assert_eq!(serde_json::to_string(&Teacher::LookaheadThree).unwrap(), "\"lookahead:3\"");
        let e = serde_json::from_str::<Teacher>("\"lookahead:2\"").unwrap_err().to_string();
        assert_eq!(e, "unknown variant `lookahead:2`, expected one of `myopic`, `lookahead`, `lookahead:3`, `team` at line 1 column 13");
        assert_eq!(serde_json::from_str::<Teacher>("{\"team\": null}").unwrap(), Teacher::Team);
    }

    /// The paper's width up to the same limit, whatever the training, and the site's above it.
    #[test]
    fn the_default_width_is_the_papers_up_to_the_lookahead_limit() {
        assert_eq!((default_hidden(1), default_hidden(LOOKAHEAD_MAX_STATES)), (PAPER_HIDDEN, PAPER_HIDDEN));
        assert_eq!((default_hidden(LOOKAHEAD_MAX_STATES + 1), default_hidden(120_000)), (SITE_HIDDEN, SITE_HIDDEN));
        assert_eq!(TrainConfig::paper(Objective::Type, Estimator::Paper).hidden, PAPER_HIDDEN);
    }
}
