//! `imas2`: the IMAS² command line.

use std::io::Write;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use planner::baseline::Selector;
use planner::evaluate::evaluate;
use planner::experiment::Budget;
use planner::plan::{PlanConfig, Progress};
use planner::policy::{SensingPolicy, SimplePolicy};
use planner::scenarios::{load, parse_sensor_ids, render_map};
use planner::team::Participant;
use planner::train::{Backend, Estimator, TrainConfig};
use serde::Serialize;
use shared::model::Model;
use shared::scenario::{Scenario, BUILTIN};
use shared::world::{Evaluation, Objective};

/// Joint sensor selection and information-theoretic sensing policies (IMAS²).
#[derive(Parser)]
#[command(name = "imas2", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List, show, validate or export scenarios.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Estimate H(Z|Y) (or H(X_e|Y)) and MAP accuracy of a sensor set under simple policies.
    Evaluate(EvaluateArgs),
    /// Empirical checks of the paper's set-function properties.
    #[command(subcommand)]
    Analyze(AnalyzeCommand),
    /// IMAS²: select k sensors greedily, training each candidate's LSTM policy.
    Plan(PlanArgs),
    /// Baselines: independent policy gradient on a fixed set, and brute force over all sets.
    #[command(subcommand)]
    Baseline(BaselineCommand),
    /// Regenerate the paper's experiments on our reconstruction.
    #[command(subcommand)]
    Experiment(ExperimentCommand),
    /// Distil a plan's LSTM policies into finite-state controller blobs (DIR/blobs/, DIR/fidelity.json).
    Distill(DistillArgs),
    /// Show a controller blob's header and tables; exits non-zero with the decoder's error on a bad blob.
    Inspect {
        /// The .fsc file.
        file: std::path::PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Write golden test vectors (readings and the host runtime's outputs) for a plan's blobs, for firmware tests.
    Golden {
        /// Plan directory with blobs/.
        #[arg(long)]
        plan: std::path::PathBuf,
        /// Output directory: `sensor-<id>.fsc`, `sensor-<id>.vec` and cases.rs.
        #[arg(long)]
        out: std::path::PathBuf,
        /// Episodes per sensor.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// The whole pipeline: plan, distil, multi-process simulation (sim-host), report. Every stage resumes from --out.
    Run(RunArgs),
    /// Write DIR/report/index.html (and report.json) from what the stages left in DIR.
    Report {
        /// Run or plan directory.
        #[arg(long)]
        dir: std::path::PathBuf,
    },
    /// Write a controller blob's graph as Graphviz (dot) or Cassandra's policy graph (pg).
    ExportGraph {
        /// The .fsc file.
        file: std::path::PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = GraphFormat::Dot)]
        format: GraphFormat,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum GraphFormat {
    /// Graphviz.
    Dot,
    /// Cassandra's .pg policy graph (argmax action per node, classes as observations).
    Pg,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Controllers {
    /// The trained LSTM policies.
    Lstm,
    /// The distilled blobs, run by the runtime crate.
    Fsc,
    /// The trained LSTM policies, stepped one episode at a time through libtorch (feature `torch`): a check of `lstm`.
    LstmTorch,
}

/// What to select from, how many, and where the results go (`plan` and `run`).
#[derive(Args)]
struct SelectionArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: String,
    /// Candidate sensor ids (`0-4`, `0,2,5`, `all`).
    #[arg(long, default_value = "all")]
    candidates: String,
    /// Sensors to select.
    #[arg(long)]
    k: usize,
    /// Output directory.
    #[arg(long)]
    out: std::path::PathBuf,
}

impl SelectionArgs {
    /// The scenario and the candidate ids.
    fn resolve(&self) -> Result<(Scenario, Vec<u32>)> {
        let scenario = load(&self.scenario)?;
        let candidates = parse_sensor_ids(&self.candidates, &scenario)?;
        Ok((scenario, candidates))
    }
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    selection: SelectionArgs,
    /// `quick` (minutes) or `paper` (N = 1000, M = 100).
    #[arg(long, value_enum, default_value_t = Budget::Quick)]
    budget: Budget,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated episodes.
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Also train IPG baselines on the random and visibility sets (and --baseline-set), for a Table 1-style comparison.
    #[arg(long)]
    baselines: bool,
    /// A fixed set for the IPG baseline, e.g. `1,3,5,6,7` (implies --baselines).
    #[arg(long)]
    baseline_set: Option<String>,
    #[command(flatten)]
    backend: BackendArgs,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct DistillArgs {
    /// Plan directory.
    #[arg(long)]
    plan: std::path::PathBuf,
    /// Largest number of nodes per controller.
    #[arg(long, default_value_t = 32)]
    max_nodes: usize,
    /// Largest number of observation classes per controller.
    #[arg(long, default_value_t = 32)]
    max_classes: usize,
    /// Rollout episodes for clustering (and as many held out for fidelity).
    #[arg(long, default_value_t = 2000)]
    rollouts: usize,
    /// Episodes of the LSTM-vs-FSC plan evaluation.
    #[arg(long, default_value_t = 4000)]
    eval_samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print fidelity.json.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Clone)]
struct TrainArgs {
    /// Policy-gradient iterations per training (N).
    #[arg(long, default_value_t = 1000)]
    iterations: usize,
    /// Episodes per iteration (M).
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f32,
    /// Gradient estimator: the paper's, or with a leave-one-out baseline.
    #[arg(long, value_enum, default_value_t = Estimator::Paper)]
    estimator: Estimator,
    /// What to infer: `type` (H(Z|Y)) or `trajectory` (H(X_e|Y)).
    #[arg(long, default_value_t = Objective::Type)]
    objective: Objective,
    /// LSTM hidden width.
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Embedding width.
    #[arg(long, default_value_t = 64)]
    embedding: usize,
    /// Episodes scoring each trained candidate, and in the final evaluation.
    #[arg(long, default_value_t = 2000)]
    eval_samples: usize,
    #[command(flatten)]
    backend: BackendArgs,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl TrainArgs {
    /// The training configuration, once this build and machine can run its backend.
    fn config(&self) -> Result<TrainConfig> {
        Ok(TrainConfig {
            iterations: self.iterations,
            samples: self.samples,
            learning_rate: self.learning_rate,
            estimator: self.estimator,
            objective: self.objective,
            embedding: self.embedding,
            hidden: self.hidden,
            backend: self.backend.backend()?,
        })
    }

    fn progress(&self) -> Progress {
        if self.quiet { Progress::Quiet } else { Progress::Bar }
    }
}

/// Which implementation trains the policies (`plan`, `baseline`, `run`).
#[derive(Args, Clone)]
struct BackendArgs {
    /// Policy implementation during training: the native LSTM and BPTT, or libtorch (needs a build with `--features torch`).
    #[arg(long, value_enum, default_value_t = BackendArg::Native)]
    backend: BackendArg,
    /// Device of the torch backend.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

impl BackendArgs {
    /// The backend, once this build and machine can run it.
    fn backend(&self) -> Result<Backend> {
        let backend = match (self.backend, self.device) {
            (BackendArg::Native, DeviceArg::Cpu) => Backend::Native,
            (BackendArg::Native, DeviceArg::Cuda) => bail!("--device cuda needs --backend torch (the native backend runs on the CPU)"),
            (BackendArg::Torch, DeviceArg::Cpu) => Backend::TorchCpu,
            (BackendArg::Torch, DeviceArg::Cuda) => Backend::TorchCuda,
        };
        backend.check().map_err(anyhow::Error::msg)?;
        #[cfg(feature = "torch")]
        if backend == Backend::TorchCpu {
            // Candidates already train in parallel, one per worker thread.
            tch::set_num_threads(1);
        }
        Ok(backend)
    }
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum BackendArg {
    /// Hand-written BPTT.
    Native,
    /// libtorch autograd.
    Torch,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DeviceArg {
    /// CPU.
    Cpu,
    /// The first CUDA device.
    Cuda,
}

#[derive(Args)]
struct PlanArgs {
    #[command(flatten)]
    selection: SelectionArgs,
    /// Continue an interrupted run in --out from its checkpoints.
    #[arg(long)]
    resume: bool,
    /// Print plan.json instead of a summary.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(Subcommand)]
enum BaselineCommand {
    /// Independent policy gradient: train all policies of one set at once.
    Ipg(IpgArgs),
    /// IPG on every k-subset of the candidates; the best found, and the greedy/optimum ratio.
    BruteForce(BruteForceArgs),
}

#[derive(Args)]
struct IpgArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: String,
    /// The sensor set, e.g. `1,3,5,6,7`.
    #[arg(long, conflicts_with = "selector")]
    set: Option<String>,
    /// Choose the set: `random` (seeded by --seed) or `visibility` (greedy maximum view coverage).
    #[arg(long, value_enum)]
    selector: Option<Selector>,
    /// Set size for --selector.
    #[arg(long)]
    k: Option<usize>,
    /// Candidates the selector picks from.
    #[arg(long, default_value = "all")]
    candidates: String,
    /// Output directory (baseline.json, policies, curve).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Print baseline.json instead of a summary.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(Args)]
struct BruteForceArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: String,
    /// Candidate sensor ids.
    #[arg(long, default_value = "0-4")]
    candidates: String,
    /// Set size.
    #[arg(long, default_value_t = 3)]
    k: usize,
    /// Output directory: brute-force.json, and the IMAS² plan it compares with under imas2/.
    #[arg(long)]
    out: std::path::PathBuf,
    /// Print brute-force.json instead of a summary.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(Subcommand)]
enum ExperimentCommand {
    /// Table 1 and the entropy-vs-sensors study, as markdown and JSON, beside the paper's numbers.
    Paper {
        /// Output directory.
        #[arg(long)]
        out: std::path::PathBuf,
        /// `quick` (minutes) or `paper` (N = 1000, M = 100).
        #[arg(long, value_enum, default_value_t = Budget::Quick)]
        budget: Budget,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[command(flatten)]
        backend: BackendArgs,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
}

#[derive(Subcommand)]
enum ScenarioCommand {
    /// One built-in scenario per line: name, then description.
    List,
    /// An ASCII map of a scenario with its sensors.
    Show {
        /// Built-in name or TOML file.
        scenario: String,
    },
    /// Exit 0 if the file is a valid scenario, else print the error and exit 1.
    Validate {
        /// TOML file.
        file: String,
    },
    /// Print a scenario as TOML (accepted by `validate`).
    Export {
        /// Built-in name or TOML file.
        scenario: String,
    },
}

#[derive(Args)]
struct CommonEval {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: Option<String>,
    /// Episodes to sample.
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// What to infer: `type` (H(Z|Y)) or `trajectory` (H(X_e|Y)).
    #[arg(long, default_value_t = Objective::Type)]
    objective: Objective,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct EvaluateArgs {
    #[command(flatten)]
    common: CommonEval,
    /// Sensor ids: `none`, `all`, `0,3,5`, `0-4`.
    #[arg(long, conflicts_with = "plan")]
    sensors: Option<String>,
    /// `uniform`, `cycle` or `fixed:NW|NE|SW|SE`; one for all sensors, or a comma list, one per sensor.
    #[arg(long, default_value = "uniform", conflicts_with = "plan")]
    policy: String,
    /// Evaluate the trained policies of this plan directory instead (its scenario and selected sensors).
    #[arg(long, conflicts_with = "scenario")]
    plan: Option<std::path::PathBuf>,
    /// With --plan: the LSTM policies, or the distilled blobs run by the runtime.
    #[arg(long, value_enum, default_value_t = Controllers::Lstm, requires = "plan")]
    controllers: Controllers,
    /// Also enumerate every observation sequence for the exact value (tiny scenarios only).
    #[arg(long)]
    exact: bool,
}

#[derive(Subcommand)]
enum AnalyzeCommand {
    /// Do marginal gains diminish (submodularity) for fixed policies? Checks every local triple on common random numbers.
    Submodularity {
        #[command(flatten)]
        common: CommonEval,
        /// Candidate sensor ids.
        #[arg(long, default_value = "all")]
        candidates: String,
        /// Policy of every sensor.
        #[arg(long, default_value = "uniform")]
        policy: SimplePolicy,
        /// Largest sensor set evaluated.
        #[arg(long, default_value_t = 3)]
        max_set_size: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Scenario(c) => scenario_command(c),
        Command::Evaluate(a) => with_threads(a.common.threads, || evaluate_command(&a)),
        Command::Plan(a) => with_threads(a.train.threads, || plan_command(&a)),
        Command::Distill(a) => with_threads(a.threads, || {
            let config = planner::distill::DistillConfig { max_nodes: a.max_nodes, max_classes: a.max_classes, rollouts: a.rollouts, seed: a.seed };
            if !(1..=255).contains(&a.max_nodes) || !(1..=255).contains(&a.max_classes) || a.rollouts == 0 || a.eval_samples < 2 {
                bail!("--max-nodes and --max-classes must be in 1..=255, --rollouts at least 1, --eval-samples at least 2");
            }
            let r = planner::distill::distill_plan(&a.plan, &config, a.eval_samples, a.seed)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                for s in &r.sensors {
                    println!(
                        "sensor {}: {} nodes, {} classes, {} bytes; action agreement {:.1} %, mean TV {:.3}  -> {}",
                        s.sensor, s.nodes, s.classes, s.bytes, 100.0 * s.actions.argmax_agreement, s.actions.mean_total_variation, s.blob
                    );
                }
                println!(
                    "plan ({} episodes): LSTM {:.4} ± {:.4} bits ({:.1} %), FSC {:.4} ± {:.4} bits ({:.1} %); ΔH = {:+.4} ± {:.4} bits",
                    r.samples, r.lstm.entropy_bits, r.lstm.std_error, 100.0 * r.lstm.accuracy, r.fsc.entropy_bits, r.fsc.std_error, 100.0 * r.fsc.accuracy, r.delta_entropy_bits, r.delta_std_error
                );
            }
            Ok(ExitCode::SUCCESS)
        }),
        Command::Inspect { file, json } => inspect_command(&file, json),
        Command::Run(a) => run_command(&a),
        Command::Report { dir } => {
            let index = planner::report::write_report(&dir)?;
            println!("{}", index.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Golden { plan, out, episodes, seed } => {
            let (report, scenario, _) = planner::plan::load_plan(&plan)?;
            let model = Model::new(&scenario)?;
            let blobs = planner::distill::load_blobs(&plan, &model, &report.selected)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut cases = String::from("// Generated by `imas2 golden`; do not edit.\npub static CASES: &[(u32, &[u8], &[u8])] = &[\n");
            for (sensor, blob) in &blobs {
                let id = model.sensors()[*sensor].id;
                let vectors = planner::graph::golden_vectors(&model, *sensor, blob, episodes, seed)?;
                std::fs::write(out.join(format!("sensor-{id}.fsc")), blob)?;
                std::fs::write(out.join(format!("sensor-{id}.vec")), &vectors)?;
                cases.push_str(&format!("    ({id}, include_bytes!(\"sensor-{id}.fsc\"), include_bytes!(\"sensor-{id}.vec\")),\n"));
            }
            cases.push_str("];\n");
            std::fs::write(out.join("cases.rs"), cases)?;
            eprintln!("wrote golden vectors for sensors {:?} to {}", report.selected, out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::ExportGraph { file, format } => {
            let bytes = std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let body = runtime::decode(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            print!("{}", match format {
                GraphFormat::Dot => planner::graph::dot(&body),
                GraphFormat::Pg => planner::graph::pg(&body),
            });
            Ok(ExitCode::SUCCESS)
        }
        Command::Baseline(BaselineCommand::Ipg(a)) => with_threads(a.train.threads, || ipg_command(&a)),
        Command::Baseline(BaselineCommand::BruteForce(a)) => with_threads(a.train.threads, || brute_force_command(&a)),
        Command::Experiment(ExperimentCommand::Paper { out, budget, seed, threads, backend, quiet }) => with_threads(threads, || {
            let progress = if quiet { Progress::Quiet } else { Progress::Bar };
            let report = planner::experiment::paper(&out, budget, backend.backend()?, seed, progress)?;
            print!("{}", report.markdown);
            eprintln!("wrote {}/experiment.md and experiment.json", out.display());
            Ok(ExitCode::SUCCESS)
        }),
        Command::Analyze(AnalyzeCommand::Submodularity { common, candidates, policy, max_set_size }) => {
            with_threads(common.threads, || {
                let scenario = load(common.scenario.as_deref().context("--scenario is required")?)?;
                let model = Model::new(&scenario)?;
                let ids = parse_sensor_ids(&candidates, &scenario)?;
                let policy = policy.build();
                let started = Instant::now();
                let report = planner::analysis::diminishing_gains(
                    &model,
                    &ids,
                    policy.as_ref(),
                    common.objective,
                    max_set_size,
                    common.samples,
                    common.seed,
                )?;
                if common.json {
                    println!("{}", serde_json::to_string_pretty(&report)?);
                } else {
                    println!(
                        "{}: {} triples (U, j, k) with |U|+2 <= {}, objective {:?}, policy {}, {} episodes each",
                        scenario.name, report.triples, max_set_size, common.objective, policy.describe(), common.samples
                    );
                    println!(
                        "gain of j grew when k joined U: {} triples ({} by more than 3 standard errors); largest growth {:.5} bits",
                        report.increased, report.significant, report.max_excess_bits
                    );
                    for v in &report.worst {
                        println!(
                            "  U = {:?}, j = {}, k = {}: +{:.5} ± {:.5} bits",
                            v.base, v.sensor, v.added, v.excess_bits, v.std_error
                        );
                    }
                    eprintln!("({:.1} s)", started.elapsed().as_secs_f64());
                }
                Ok(ExitCode::SUCCESS)
            })
        }
    }
}

fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    match threads {
        None => f(),
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => rayon::ThreadPoolBuilder::new().num_threads(n).build().context("starting worker threads")?.install(f),
    }
}

fn scenario_command(c: ScenarioCommand) -> Result<ExitCode> {
    match c {
        ScenarioCommand::List => {
            for (name, text) in BUILTIN {
                let s = Scenario::from_toml(text)?;
                println!("{name}\t{}", s.description);
            }
        }
        ScenarioCommand::Show { scenario } => {
            let s = load(&scenario)?;
            let m = Model::new(&s)?;
            print!("{}", render_map(&s, &m));
        }
        ScenarioCommand::Validate { file } => {
            let text = std::fs::read_to_string(&file).with_context(|| format!("reading {file}"))?;
            match Scenario::from_toml(&text) {
                Ok(s) => println!("{file}: valid scenario '{}', fingerprint {:016x}", s.name, s.fingerprint()),
                Err(e) => {
                    eprintln!("{file}: invalid scenario: {e}");
                    return Ok(ExitCode::FAILURE);
                }
            }
        }
        ScenarioCommand::Export { scenario } => match BUILTIN.iter().find(|b| b.0 == scenario) {
            // Built-ins keep their comments.
            Some((_, text)) => print!("{text}"),
            None => print!("{}", load(&scenario)?.to_toml()),
        },
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Serialize)]
struct EvaluateReport<'a> {
    scenario: &'a str,
    scenario_fingerprint: String,
    sensors: &'a [u32],
    policies: Vec<String>,
    seed: u64,
    #[serde(flatten)]
    evaluation: &'a Evaluation,
    #[serde(skip_serializing_if = "Option::is_none")]
    exact: Option<ExactReport>,
}

#[derive(Serialize)]
struct ExactReport {
    entropy_bits: f64,
    accuracy: f64,
    sequences: usize,
}

fn evaluate_command(a: &EvaluateArgs) -> Result<ExitCode> {
    let c = &a.common;
    if c.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if let Some(dir) = &a.plan {
        let (plan, scenario, policies) = planner::plan::load_plan(dir)?;
        let started = Instant::now();
        let evaluation = match a.controllers {
            Controllers::Lstm => planner::plan::evaluate_plan(&scenario, &policies, plan.objective, c.samples, c.seed)?,
            Controllers::Fsc => {
                let model = Model::new(&scenario)?;
                let blobs = planner::distill::load_blobs(dir, &model, &plan.selected)?;
                planner::distill::evaluate_controllers(&model, &blobs, plan.objective, c.samples, c.seed)?
            }
            Controllers::LstmTorch => evaluate_on_torch(&scenario, &policies, plan.objective, c.samples, c.seed)?,
        };
        let elapsed = started.elapsed();
        let ids = plan.selected.clone();
        let kind = match a.controllers {
            Controllers::Lstm => "lstm",
            Controllers::Fsc => "fsc",
            Controllers::LstmTorch => "lstm-torch",
        };
        let report = EvaluateReport {
            scenario: &scenario.name,
            scenario_fingerprint: plan.scenario_fingerprint.clone(),
            sensors: &ids,
            policies: ids.iter().map(|_| kind.to_string()).collect(),
            seed: c.seed,
            evaluation: &evaluation,
            exact: None,
        };
        return print_evaluation(&report, c, elapsed);
    }
    let scenario = load(c.scenario.as_deref().context("--scenario (or --plan) is required")?)?;
    let model = Model::new(&scenario)?;
    let ids = parse_sensor_ids(a.sensors.as_deref().context("--sensors is required with --scenario (`none` for no sensor)")?, &scenario)?;
    let specs: Vec<&str> = a.policy.split(',').map(str::trim).collect();
    if specs.len() != 1 && specs.len() != ids.len() {
        bail!("--policy: {} policies given for {} sensors (give one, or one per sensor)", specs.len(), ids.len());
    }
    let policies: Vec<Box<dyn SensingPolicy>> = (0..ids.len())
        .map(|i| specs[if specs.len() == 1 { 0 } else { i }].parse::<SimplePolicy>().map(SimplePolicy::build))
        .collect::<Result<_, String>>()
        .map_err(|e| anyhow::anyhow!("--policy: {e}"))?;
    let participants: Vec<Participant<'_>> = ids
        .iter()
        .zip(&policies)
        .map(|(&id, p)| Participant { sensor: model.sensor_index(id).expect("checked ids"), policy: p.as_ref() })
        .collect();
    let started = Instant::now();
    let evaluation = evaluate(&model, &participants, c.objective, c.samples, c.seed)?;
    let elapsed = started.elapsed();
    let exact = if a.exact {
        let e = planner::exact::exact(&model, &participants, c.objective, 5_000_000)?;
        Some(ExactReport { entropy_bits: e.entropy_bits, accuracy: e.accuracy, sequences: e.leaves })
    } else {
        None
    };
    let report = EvaluateReport {
        scenario: &scenario.name,
        scenario_fingerprint: format!("{:016x}", scenario.fingerprint()),
        sensors: &ids,
        policies: policies.iter().map(|p| p.describe()).collect(),
        seed: c.seed,
        evaluation: &evaluation,
        exact,
    };
    print_evaluation(&report, c, elapsed)
}

/// The plan's LSTMs stepped through libtorch, where this build has it.
fn evaluate_on_torch(scenario: &shared::scenario::Scenario, policies: &[(u32, planner::lstm::Lstm)], objective: Objective, samples: usize, seed: u64) -> Result<shared::world::Evaluation> {
    Backend::TorchCpu.check().map_err(anyhow::Error::msg)?;
    #[cfg(feature = "torch")]
    return planner::torch_lstm::evaluate_plan(scenario, policies, objective, samples, seed);
    #[cfg(not(feature = "torch"))]
    {
        let _ = (scenario, policies, objective, samples, seed);
        unreachable!("Backend::check refuses torch backends without the feature")
    }
}

fn print_evaluation(report: &EvaluateReport<'_>, c: &CommonEval, elapsed: std::time::Duration) -> Result<ExitCode> {
    let evaluation = report.evaluation;
    let ids = report.sensors;
    let mut out = std::io::stdout().lock();
    if c.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let what = match c.objective {
        Objective::Type => "H(Z|Y)",
        Objective::Trajectory => "H(X_e|Y)",
    };
    let sensors = if ids.is_empty() { "none".to_string() } else { ids.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",") };
    writeln!(out, "scenario {}, sensors {sensors} ({}), {} episodes, seed {}", report.scenario, report.policies.join(","), c.samples, c.seed)?;
    writeln!(out, "{what} = {:.4} ± {:.4} bits", evaluation.entropy_bits, evaluation.std_error)?;
    writeln!(out, "MAP accuracy = {:.1} % ± {:.1}", 100.0 * evaluation.accuracy, 100.0 * evaluation.accuracy_std_error)?;
    if let Some(e) = &report.exact {
        writeln!(out, "exact: {what} = {:.6} bits, accuracy {:.4} ({} observation sequences)", e.entropy_bits, e.accuracy, e.sequences)?;
    }
    writeln!(out, "confusion (rows: true type, columns: MAP type)")?;
    let width = evaluation.type_names.iter().map(|n| n.len()).max().unwrap_or(4).max(8);
    write!(out, "  {:width$}", "")?;
    for n in &evaluation.type_names {
        write!(out, " {n:>width$}")?;
    }
    writeln!(out)?;
    for (n, row) in evaluation.type_names.iter().zip(&evaluation.confusion) {
        write!(out, "  {n:width$}")?;
        for v in row {
            write!(out, " {v:>width$}")?;
        }
        writeln!(out)?;
    }
    eprintln!("({:.3} s, {:.0} episodes/s)", elapsed.as_secs_f64(), c.samples as f64 / elapsed.as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

fn plan_command(a: &PlanArgs) -> Result<ExitCode> {
    let train = a.train.config()?;
    let (scenario, candidates) = a.selection.resolve()?;
    let config = PlanConfig { candidates, k: a.selection.k, train, eval_samples: a.train.eval_samples, seed: a.train.seed };
    let report = planner::plan::plan(&a.selection.out, &scenario, &config, a.resume, a.train.progress())?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let what = match report.objective {
        Objective::Type => "H(Z|Y)",
        Objective::Trajectory => "H(X_e|Y)",
    };
    println!("scenario {}: selected {:?} from {:?} ({} bits with no sensor)", report.scenario, report.selected, report.candidates, fmt4(report.prior_entropy_bits));
    for r in &report.rounds {
        let others: Vec<String> = r.candidates.iter().map(|c| format!("{}:{}", c.sensor, fmt4(c.entropy_bits))).collect();
        let held_out = r.held_out.map(|e| format!(" (held out: {} ± {})", fmt4(e.entropy_bits), fmt4(e.std_error))).unwrap_or_default();
        println!("  round {}: sensor {} -> {what} = {} bits{held_out}, gain {} bits   [{}]", r.round, r.chosen, fmt4(r.entropy_bits), fmt4(r.gain_bits), others.join(" "));
    }
    println!("  certificate: {}", report.certificate.statement);
    let e = &report.evaluation;
    println!(
        "final evaluation ({} episodes): {what} = {} ± {} bits, accuracy {:.1} %",
        e.samples, fmt4(e.entropy_bits), fmt4(e.std_error), 100.0 * e.accuracy
    );
    println!("{:.2} ms per iteration (median), {:.1} s wall; plan in {}", report.ms_per_iteration, report.wall_seconds, a.selection.out.display());
    Ok(ExitCode::SUCCESS)
}

fn fmt4(x: f64) -> String {
    format!("{x:.4}")
}

fn ipg_command(a: &IpgArgs) -> Result<ExitCode> {
    let train = a.train.config()?;
    let scenario = load(&a.scenario)?;
    let set = match (&a.set, a.selector) {
        (Some(s), None) => parse_sensor_ids(s, &scenario)?,
        (None, Some(sel)) => {
            let k = a.k.context("--k is required with --selector")?;
            let candidates = parse_sensor_ids(&a.candidates, &scenario)?;
            planner::baseline::select(&scenario, &candidates, k, sel, a.train.seed)?
        }
        _ => bail!("give exactly one of --set or --selector"),
    };
    let selector = a.selector.map(|s| format!("{s:?}").to_lowercase()).unwrap_or_else(|| "fixed".into());
    let report = planner::baseline::ipg(a.out.as_deref(), &scenario, &set, &selector, &train, a.train.eval_samples, a.train.seed, a.train.progress())?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let e = &report.evaluation;
        println!(
            "IPG on {} set {:?}: H = {} ± {} bits, accuracy {:.1} %, {:.2} ms per iteration",
            selector, report.set, fmt4(e.entropy_bits), fmt4(e.std_error), 100.0 * e.accuracy, report.ms_per_iteration
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn brute_force_command(a: &BruteForceArgs) -> Result<ExitCode> {
    let train = a.train.config()?;
    let scenario = load(&a.scenario)?;
    let candidates = parse_sensor_ids(&a.candidates, &scenario)?;
    let report = planner::baseline::brute_force(&a.out, &scenario, &candidates, a.k, &train, a.train.eval_samples, a.train.seed, a.train.progress())?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for s in &report.sets {
            println!("  {:?}: {} ± {} bits", s.set, fmt4(s.entropy_bits), fmt4(s.std_error));
        }
        println!("best set {:?}: {} bits; IMAS² {:?}: {} bits", report.best_set, fmt4(report.best_entropy_bits), report.greedy_set, fmt4(report.greedy_entropy_bits));
        println!(
            "greedy / best IPG set entropy reduction: {:.3}; greedy / best found: {:.3}",
            report.greedy_to_best_ipg_ratio, report.greedy_to_optimum_ratio
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn inspect_command(file: &std::path::Path, json: bool) -> Result<ExitCode> {
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let body = match runtime::decode(&bytes) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{}: invalid controller blob: {e}", file.display());
            return Ok(ExitCode::FAILURE);
        }
    };
    let summary = planner::graph::summary(&body, bytes.len());
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", planner::graph::describe(&summary));
    }
    Ok(ExitCode::SUCCESS)
}

fn run_command(a: &RunArgs) -> Result<ExitCode> {
    let (scenario, candidates) = a.selection.resolve()?;
    let k = a.selection.k;
    let (train, eval_samples) = a.budget.settings();
    let train = TrainConfig { backend: a.backend.backend()?, ..train };
    let progress = if a.quiet { Progress::Quiet } else { Progress::Bar };
    let dir = &a.selection.out;
    eprintln!("[1/4] plan: IMAS², {k} of {:?}, {:?} budget", candidates, a.budget);
    let config = PlanConfig { candidates, k, train, eval_samples, seed: a.seed };
    let plan = planner::plan::plan(dir, &scenario, &config, true, progress)?;
    eprintln!("[2/4] distil into finite-state controllers");
    if !dir.join("fidelity.json").exists() {
        let rollouts = if a.budget == Budget::Quick { 1000 } else { 2000 };
        planner::distill::distill_plan(dir, &planner::distill::DistillConfig { max_nodes: 32, max_classes: 32, rollouts, seed: a.seed }, 2 * eval_samples, a.seed)?;
    }
    eprintln!("[3/4] simulate: one sensor-node process per controller, {} episodes", a.episodes);
    let sim_json = dir.join("simulation.json");
    if !sim_json.exists() {
        let exe = std::env::current_exe()?.with_file_name("sim-host");
        if !exe.exists() {
            bail!("{} not found: build it beside imas2 with `cargo build --release -p sim-host`", exe.display());
        }
        let out = std::process::Command::new(&exe)
            .args(["--plan".as_ref(), dir.as_os_str(), "--episodes".as_ref(), a.episodes.to_string().as_ref(), "--seed".as_ref(), a.seed.to_string().as_ref(), "--json".as_ref(), "--log".as_ref(), dir.join("episodes.jsonl").as_os_str()])
            .stderr(std::process::Stdio::inherit())
            .output()
            .with_context(|| format!("running {}", exe.display()))?;
        if !out.status.success() {
            bail!("sim-host failed ({})", out.status);
        }
        shared::run::write_atomically(&sim_json, &out.stdout)?;
    }
    if a.baselines || a.baseline_set.is_some() {
        eprintln!("[+] IPG baselines on the same budgets and evaluation episodes");
        let mut sets = vec![
            ("random", planner::baseline::select(&scenario, &config.candidates, k, Selector::Random, a.seed)?),
            ("visibility", planner::baseline::select(&scenario, &config.candidates, k, Selector::Visibility, a.seed)?),
        ];
        if let Some(spec) = &a.baseline_set {
            sets.insert(0, ("fixed", parse_sensor_ids(spec, &scenario)?));
        }
        for (name, set) in sets {
            let out = dir.join("baselines").join(name);
            if !out.join("baseline.json").exists() {
                planner::baseline::ipg(Some(&out), &scenario, &set, name, &train, eval_samples, a.seed, progress)?;
            }
        }
    }
    eprintln!("[4/4] report");
    let index = planner::report::write_report(dir)?;
    let sim: serde_json::Value = serde_json::from_slice(&std::fs::read(&sim_json)?)?;
    println!("scenario {}: selected {:?}", plan.scenario, plan.selected);
    println!(
        "  planner: H(Z|Y) = {:.4} ± {:.4} bits, accuracy {:.1} % ({} episodes)",
        plan.evaluation.entropy_bits, plan.evaluation.std_error, 100.0 * plan.evaluation.accuracy, plan.evaluation.samples
    );
    println!(
        "  simulation ({} episodes, {} faults): H = {:.4} ± {:.4} bits, accuracy {:.1} %, step p50 {:.0} µs",
        sim["episodes"],
        sim["faults"].as_array().map(|f| f.len()).unwrap_or(0),
        sim["entropy_bits"].as_f64().unwrap_or(f64::NAN),
        sim["std_error"].as_f64().unwrap_or(f64::NAN),
        100.0 * sim["accuracy"].as_f64().unwrap_or(f64::NAN),
        sim["latency"]["p50_us"].as_f64().unwrap_or(f64::NAN)
    );
    println!("  certificate: {}", plan.certificate.statement);
    println!("  report: {}", index.display());
    Ok(ExitCode::SUCCESS)
}
