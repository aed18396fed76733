//! Argument groups shared by several subcommands, and their parsers.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::Args;
use planner::selection::baseline::Selector;
use planner::experiment::Budget;
use planner::scenarios::{load, parse_sensor_ids};
use planner::selection::config::{PlanConfig, Schedule};
use planner::training::config::{Backend, Estimator, Teacher, TrainConfig, Training};
use shared::scenario::Scenario;
use shared::world::Objective;

/// A library enum the command line offers by name.
pub trait Choice: Copy + Send + Sync + 'static {
    /// Every value, in the order `--help` lists them.
    fn all() -> &'static [Self];
    /// Its name on the command line.
    fn name(self) -> &'static str;
}

macro_rules! choice {
    ($t:ty) => {
        impl Choice for $t {
            fn all() -> &'static [Self] {
                &<$t>::ALL
            }
            fn name(self) -> &'static str {
                <$t>::name(self)
            }
        }
    };
}
choice!(Objective);
choice!(Estimator);
choice!(Selector);
choice!(Budget);
choice!(Schedule);
choice!(Teacher);
choice!(Training);

/// A parser accepting exactly the names of `T`, listed by `--help`.
pub fn choice<T: Choice>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::all().iter().map(|c| c.name())).map(|s| *T::all().iter().find(|c| c.name() == s).expect("the parser admits only these names"))
}

/// `--shortlist K` or `--shortlist all`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShortlistArg {
    /// Train the `K` best screened candidates of each round.
    Keep(usize),
    /// Train every remaining candidate (no screen).
    All,
}

impl ShortlistArg {
    /// `all` or a whole number.
    pub fn parse(s: &str) -> Result<ShortlistArg, String> {
        match s {
            "all" => Ok(ShortlistArg::All),
            _ => s.parse().map(ShortlistArg::Keep).map_err(|_| format!("'{s}': expected a number of candidates or `all`")),
        }
    }

    /// The shortlist a plan runs with: the one given, else on a resume the one its directory's plan was
    /// started with (`recorded`, absent from a plan started before shortlists were a default: none),
    /// else `default` (the training's, [`planner::training::config::TrainingDefaults::shortlist`]).
    pub fn resolve(given: Option<ShortlistArg>, recorded: Option<&PlanConfig>, default: Option<usize>) -> Option<usize> {
        match (given, recorded) {
            (Some(ShortlistArg::Keep(k)), _) => Some(k),
            (Some(ShortlistArg::All), _) => None,
            (None, Some(config)) => config.shortlist,
            (None, None) => default,
        }
    }
}

/// The number of states of `scenario`'s model, which the default training depends on.
pub fn model_states(scenario: &Scenario) -> Result<usize> {
    Ok(shared::model::Model::new(scenario)?.state_count())
}

/// Most worker threads (`--threads`).
pub const MAX_THREADS: u64 = 1024;
/// Most episodes of one evaluation or simulation (`--samples`, `--eval-samples`, `--episodes`).
pub const MAX_EPISODES: u64 = 100_000_000;
/// Most training iterations (`--iterations`, `--imitate-myopic`) and episodes per iteration (`--samples`).
pub const MAX_ITERATIONS: u64 = 10_000_000;
/// Widest LSTM layer (`--hidden`, `--embedding`).
pub const MAX_WIDTH: u64 = 4096;

/// A count option's parser: a `usize` in `range`, refused by clap with the range otherwise.
pub fn count(range: std::ops::RangeInclusive<u64>) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(range)
}

/// Refuses work whose memory estimate, `bytes`, exceeds what the machine has available
/// (`MemAvailable` of /proc/meminfo), naming `what` (the options that size it).
pub fn check_memory(what: &str, bytes: f64) -> Result<()> {
    if let Some(available) = shared::run::available_memory() {
        if bytes > available as f64 {
            bail!("{what}: needs about {} of memory, and this process has {} available (the least of the machine's free memory, `ulimit -v` and its cgroup's limit); ask for less", gib(bytes), gib(available as f64));
        }
    }
    Ok(())
}

/// A number of bytes in GiB (or MiB below one GiB).
fn gib(bytes: f64) -> String {
    if bytes >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", bytes / (1u64 << 30) as f64)
    } else {
        format!("{:.0} MiB", bytes / (1u64 << 20) as f64)
    }
}

/// Runs `f` on `threads` worker threads (all cores when `None`).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    match threads {
        None => f(),
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => rayon::ThreadPoolBuilder::new().num_threads(n).build().context("starting worker threads")?.install(f),
    }
}

/// What to select from, how many, and where the results go (`plan` and `run`).
#[derive(Args)]
#[command(next_help_heading = "Selection")]
pub struct SelectionArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Candidate sensor ids (`0-4`, `0,2,5`, `all`).
    #[arg(long, default_value = "all")]
    pub candidates: String,
    /// Sensors to select, at most 256 (the most candidates a scenario has).
    #[arg(long, value_parser = count(0..=shared::scenario::MAX_SENSORS as u64))]
    pub k: usize,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

impl SelectionArgs {
    /// The scenario and the candidate ids.
    pub fn resolve(&self) -> Result<(Scenario, Vec<u32>)> {
        let scenario = load(&self.scenario)?;
        let candidates = parse_sensor_ids(&self.candidates, &scenario)?;
        Ok((scenario, candidates))
    }
}

/// Training settings (`plan`, `baseline`). docs/guide/training.md gives every default and why.
#[derive(Args, Clone)]
#[command(next_help_heading = "Training")]
pub struct TrainArgs {
    /// Recipe: `imitation` (long imitation of the lookahead or myopic policy, then one gradient
    /// iteration), `gradient` (short warm start, then the policy gradient) or `auto` (the measured best).
    #[arg(long, value_parser = choice::<Training>(), default_value = "auto")]
    pub training: Training,
    /// Policy-gradient iterations per training (N), at most 10000000 [default: from --training].
    #[arg(long, value_parser = count(0..=MAX_ITERATIONS))]
    pub iterations: Option<usize>,
    /// Episodes per iteration (M), at most 10000000.
    #[arg(long, default_value_t = 100, value_parser = count(0..=MAX_ITERATIONS))]
    pub samples: usize,
    /// Adam learning rate of the policy gradient.
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f32,
    /// Gradient estimator: `paper` (eq. 11–12), `baseline`, `stepwise` or `counterfactual` (every view
    /// compared at one step; the measured best).
    #[arg(long, value_parser = choice::<Estimator>(), default_value = "counterfactual")]
    pub estimator: Estimator,
    /// What to infer: the type (H(Z|Y)) or the whole trajectory (H(X_e|Y)) [default: type; with
    /// --resume, the plan's].
    #[arg(long, value_parser = choice::<Objective>())]
    pub objective: Option<Objective>,
    /// LSTM hidden width, at most 4096 [default: 64 up to 1000 states, 32 above].
    #[arg(long, value_parser = count(0..=MAX_WIDTH))]
    pub hidden: Option<usize>,
    /// Embedding width, at most 4096.
    #[arg(long, default_value_t = 64, value_parser = count(0..=MAX_WIDTH))]
    pub embedding: usize,
    /// Warm start: iterations imitating the --teacher before the policy gradient (0: none, as the
    /// paper) [default: from --training].
    #[arg(long, value_parser = count(0..=MAX_ITERATIONS))]
    pub imitate_myopic: Option<usize>,
    /// Adam learning rate of the warm start's imitation.
    #[arg(long, default_value_t = 1e-3)]
    pub imitation_learning_rate: f32,
    /// Share of the teacher's probability spread evenly over the views while imitating [default: from
    /// --training].
    #[arg(long)]
    pub imitation_smoothing: Option<f64>,
    /// The policy the warm start imitates: `myopic`, `lookahead`, `lookahead:3` or `team`, each the
    /// --objective's [default: from --training].
    #[arg(long, value_parser = choice::<Teacher>())]
    pub teacher: Option<Teacher>,
    /// Keep a candidate's imitated network when it scores better than its policy-gradient result.
    #[arg(long)]
    pub keep_warm_start: bool,
    /// `--estimator counterfactual`: steps per episode at which every other view is played, at most 1000.
    #[arg(long, default_value_t = 1, value_parser = count(0..=1000))]
    pub branch_steps: usize,
    /// Episodes scoring each trained candidate, and in the final evaluation; at most 100000000.
    #[arg(long, default_value_t = 2000, value_parser = count(0..=MAX_EPISODES), help_heading = "Evaluation")]
    pub eval_samples: usize,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0, help_heading = "Output")]
    pub seed: u64,
    /// Worker threads, at most 1024 (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = count(1..=MAX_THREADS), help_heading = "Output")]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long, help_heading = "Output")]
    pub quiet: bool,
}

impl TrainArgs {
    /// The objective to train for: `--objective`, else `recorded` (the objective of the plan resumed),
    /// else the type.
    pub fn objective(&self, recorded: Option<Objective>) -> Objective {
        self.objective.or(recorded).unwrap_or(Objective::Type)
    }

    /// The training configuration for `objective` on a model of `states` states, once this build and
    /// machine can run its backend.
    pub fn config(&self, states: usize, objective: Objective) -> Result<TrainConfig> {
        let d = self.training.defaults(states, objective);
        Ok(TrainConfig {
            iterations: self.iterations.unwrap_or(d.iterations),
            samples: self.samples,
            learning_rate: self.learning_rate,
            estimator: self.estimator,
            objective,
            embedding: self.embedding,
            hidden: self.hidden.unwrap_or(planner::training::config::default_hidden(states)),
            backend: self.backend.backend()?,
            imitate_myopic: self.imitate_myopic.unwrap_or(d.imitate_myopic),
            keep_warm_start: self.keep_warm_start,
            branch_steps: self.branch_steps,
            // Stored only where it differs from the policy gradient's rate (the configuration's `None`), so
            // that plans made before this option had its own default resume unchanged.
            imitation_learning_rate: (self.imitation_learning_rate != self.learning_rate).then_some(self.imitation_learning_rate),
            imitation_smoothing: self.imitation_smoothing.unwrap_or(d.imitation_smoothing),
            teacher: self.teacher.unwrap_or(d.teacher),
        })
    }
}

/// Which implementation trains the policies (`plan`, `baseline`, `run`, `experiment`).
#[derive(Args, Clone)]
pub struct BackendArgs {
    /// Policy implementation during training: the native LSTM and BPTT, or libtorch (needs a build with `--features torch`).
    #[arg(long, value_enum, default_value_t = BackendArg::Native)]
    pub backend: BackendArg,
    /// Device of the torch backend.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
}

impl BackendArgs {
    /// The backend, once this build and machine can run it.
    pub fn backend(&self) -> Result<Backend> {
        let backend = match (self.backend, self.device) {
            (BackendArg::Native, DeviceArg::Cpu) => Backend::Native,
            (BackendArg::Native, DeviceArg::Cuda) => bail!("--device cuda needs --backend torch (the native backend runs on the CPU)"),
            (BackendArg::Torch, DeviceArg::Cpu) => Backend::TorchCpu,
            (BackendArg::Torch, DeviceArg::Cuda) => Backend::TorchCuda,
        };
        backend.activate().map_err(anyhow::Error::msg)?;
        Ok(backend)
    }
}

/// `--backend`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendArg {
    /// Hand-written BPTT.
    Native,
    /// libtorch autograd.
    Torch,
}

/// `--device`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceArg {
    /// CPU.
    Cpu,
    /// The first CUDA device.
    Cuda,
}

/// Settings of every Monte-Carlo evaluation (`evaluate`, `analyze`).
#[derive(Args)]
pub struct CommonEval {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    pub scenario: Option<String>,
    /// Episodes to sample, at most 100000000 (and what the machine's memory holds).
    #[arg(long, default_value_t = 2000, value_parser = count(0..=MAX_EPISODES))]
    pub samples: usize,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// What to infer: the type (H(Z|Y)) or the whole trajectory (H(X_e|Y)) [default: type; with
    /// --plan, what the plan infers, and another one only with --objective-override].
    #[arg(long, value_parser = choice::<Objective>())]
    pub objective: Option<Objective>,
    /// Worker threads, at most 1024 (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = count(1..=MAX_THREADS))]
    pub threads: Option<usize>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

impl CommonEval {
    /// The objective of an evaluation given no plan: `--objective`, else the type.
    pub fn chosen_objective(&self) -> Objective {
        self.objective.unwrap_or(Objective::Type)
    }
}

/// The objective a command scores a plan on (the plan in `dir`, trained to infer `recorded`): the
/// plan's own when `--objective` is not given (`given`) or names it; another one only when
/// `overridden` (`--objective-override`), and otherwise an error naming both.
pub fn plan_objective(given: Option<Objective>, overridden: bool, recorded: Objective, dir: &Path) -> Result<Objective> {
    match given {
        None => Ok(recorded),
        Some(o) if o == recorded || overridden => Ok(o),
        Some(o) => bail!(
            "--objective {}: the plan in {} infers {} (--objective {}); leave --objective out to score it on the plan's objective, or add --objective-override to score it on {} all the same",
            o.name(),
            dir.display(),
            recorded.label(),
            recorded.name(),
            o.label()
        ),
    }
}

/// `x` with four decimals.
pub fn fmt4(x: f64) -> String {
    format!("{x:.4}")
}
