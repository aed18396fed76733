//! `imas2`: the IMAS² command line.

use std::io::Write;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use planner::episode::Participant;
use planner::evaluate::{evaluate, Evaluation, Objective};
use planner::policy::{SensingPolicy, SimplePolicy};
use planner::scenarios::{load, parse_sensor_ids, render_map};
use serde::Serialize;
use shared::model::Model;
use shared::scenario::{Scenario, BUILTIN};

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
    scenario: String,
    /// Episodes to sample.
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// What to infer.
    #[arg(long, value_enum, default_value_t = Objective::Type)]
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
    #[arg(long)]
    sensors: String,
    /// `uniform`, `cycle` or `fixed:NW|NE|SW|SE`; one for all sensors, or a comma list, one per sensor.
    #[arg(long, default_value = "uniform")]
    policy: String,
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
        Command::Analyze(AnalyzeCommand::Submodularity { common, candidates, policy, max_set_size }) => {
            with_threads(common.threads, || {
                let scenario = load(&common.scenario)?;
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
    let scenario = load(&c.scenario)?;
    let model = Model::new(&scenario)?;
    let ids = parse_sensor_ids(&a.sensors, &scenario)?;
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
    if c.samples == 0 {
        bail!("--samples must be at least 1");
    }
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
    writeln!(out, "scenario {}, sensors {sensors} ({}), {} episodes, seed {}", scenario.name, report.policies.join(","), c.samples, c.seed)?;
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
