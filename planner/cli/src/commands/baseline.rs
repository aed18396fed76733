//! `imas2 baseline`: independent policy gradient on one set, and brute force over all sets.

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use planner::selection::baseline::Selector;
use planner::policy::named::PolicySpec;
use planner::scenarios::{load, parse_sensor_ids};
use planner::policy::team::Participant;
use serde::Serialize;
use shared::model::Model;
use shared::world::Objective;

use crate::args::{choice, fmt4, model_states, plan_objective, with_threads, TrainArgs};
use crate::progress::reporter;

#[derive(Subcommand)]
pub enum BaselineCommand {
    /// Independent policy gradient: train all policies of one set at once.
    Ipg(IpgArgs),
    /// IPG on every k-subset of the candidates; the best found, and the greedy/optimum ratio.
    BruteForce(BruteForceArgs),
    /// The best static assignment of a set (each sensor a fixed view, the cycle or uniform, by coordinate
    /// descent), then it, uniform, cycle, myopic, the two-step lookahead policy, the pooled reference and
    /// the every-view bound on fresh episodes with paired differences.
    Static(StaticArgs),
    /// The exact Bayes-optimal policy of one sensor alone (dynamic programming over its history tree; tiny
    /// scenarios), beside the exact values of the simple, myopic and lookahead (two and three steps) policies.
    Optimal(OptimalArgs),
}

#[derive(Args)]
pub struct StaticArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long, required_unless_present = "plan", conflicts_with = "plan")]
    scenario: Option<String>,
    /// The sensor set, e.g. `4,5,6,7,8`.
    #[arg(long, required_unless_present = "plan", conflicts_with = "plan")]
    sensors: Option<String>,
    /// A plan directory instead: its scenario and selected sensors, and its trained policies as one more row.
    #[arg(long)]
    plan: Option<std::path::PathBuf>,
    /// Episodes scoring each assignment during the search (common random numbers).
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Fresh episodes of the comparison.
    #[arg(long, default_value_t = 4000)]
    eval_samples: usize,
    /// What to infer: the type (H(Z|Y)) or the whole trajectory (H(X_e|Y)) [default: type; with
    /// --plan, what the plan infers, and another one only with --objective-override].
    #[arg(long, value_parser = choice::<Objective>())]
    objective: Option<Objective>,
    /// With --plan: score every row on --objective even where the plan infers another.
    #[arg(long, requires_all = ["plan", "objective"])]
    objective_override: bool,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads, at most 1024 (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = crate::args::count(1..=crate::args::MAX_THREADS))]
    threads: Option<usize>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct OptimalArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: String,
    /// The sensor's id.
    #[arg(long)]
    sensor: u32,
    /// What to infer: the type (H(Z|Y)) or the whole trajectory (H(X_e|Y)).
    #[arg(long, value_parser = choice::<Objective>(), default_value = "type")]
    objective: Objective,
    /// Refuse (before searching) a history tree that may hold more nodes.
    #[arg(long, default_value_t = planner::policy::named::OPTIMAL_MAX_NODES)]
    max_nodes: usize,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct IpgArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long)]
    scenario: String,
    /// The sensor set, e.g. `1,3,5,6,7`.
    #[arg(long, conflicts_with = "selector")]
    set: Option<String>,
    /// Choose the set: `random` (seeded by --seed) or `visibility` (greedy maximum view coverage).
    #[arg(long, value_parser = choice::<Selector>())]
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
pub struct BruteForceArgs {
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

/// Runs `imas2 baseline …`.
pub fn run(command: BaselineCommand) -> Result<ExitCode> {
    match command {
        BaselineCommand::Ipg(a) => with_threads(a.train.threads, || ipg(&a)),
        BaselineCommand::BruteForce(a) => with_threads(a.train.threads, || brute_force(&a)),
        BaselineCommand::Static(a) => with_threads(a.threads, || static_assignment(&a)),
        BaselineCommand::Optimal(a) => optimal(&a),
    }
}

fn static_assignment(a: &StaticArgs) -> Result<ExitCode> {
    if a.samples < 2 || a.eval_samples < 2 {
        bail!("--samples and --eval-samples must be at least 2");
    }
    let (scenario, ids, lstms, objective) = match &a.plan {
        Some(dir) => {
            let (plan, scenario, policies) = planner::selection::plan::load_plan(dir)?;
            let objective = plan_objective(a.objective, a.objective_override, plan.objective, dir)?;
            (scenario, plan.selected, policies, objective)
        }
        None => {
            let scenario = load(a.scenario.as_deref().expect("clap requires it"))?;
            let ids = parse_sensor_ids(a.sensors.as_deref().expect("clap requires it"), &scenario)?;
            (scenario, ids, Vec::new(), a.objective.unwrap_or(Objective::Type))
        }
    };
    let model = Model::new(&scenario)?;
    let mut others = Vec::new();
    if !lstms.is_empty() {
        others.push(("trained".to_string(), lstms.into_iter().map(|(_, l)| Box::new(planner::training::lstm::FrozenLstm::new(l)) as Box<dyn planner::policy::SensingPolicy>).collect()));
    }
    let r = planner::policy::untrained::static_baseline(&model, &scenario.name, &ids, objective, a.samples, a.eval_samples, a.seed, others, reporter(false).as_ref())?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    let what = objective.label();
    outln!("{} sensors {:?}: best static assignment [{}] after {} passes ({what} {} bits on the {} search episodes)", r.scenario, r.sensors, r.assignment.join(", "), r.passes, fmt4(r.search_entropy_bits), r.search_samples);
    outln!("on {} fresh episodes: {what}, accuracy, and paired differences to the best static assignment and to myopic (pooled: every sensor on all the set's observations, a reference no decentralised policy has; every-view: each sensor through all four views at once, a bound no policy of these sensors goes below):", r.eval_samples);
    for row in &r.rows {
        outln!(
            "  {:<16} {} ± {} bits  {:5.1} %   vs static {:+.4} ± {:.4}   vs myopic {:+.4} ± {:.4}",
            row.policy,
            fmt4(row.score.entropy_bits),
            fmt4(row.score.std_error),
            100.0 * row.score.accuracy,
            row.minus_static_bits,
            row.minus_static_std_error,
            row.minus_myopic_bits,
            row.minus_myopic_std_error
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Serialize)]
struct OptimalReport {
    scenario: String,
    sensor: u32,
    objective: Objective,
    entropy_bits: f64,
    tree_nodes: usize,
    first_action: String,
    nodes_searched: usize,
    /// Exact values of the other policies alone, for comparison.
    others: Vec<(String, f64)>,
}

fn optimal(a: &OptimalArgs) -> Result<ExitCode> {
    let scenario = load(&a.scenario)?;
    let model = Model::new(&scenario)?;
    let sensor = model.sensor_index(a.sensor).with_context(|| format!("--sensor: the scenario has no sensor {}", a.sensor))?;
    let opt = planner::policy::optimal::optimal(&model, sensor, a.objective, a.max_nodes)?;
    let mut others = Vec::new();
    let mut names: Vec<PolicySpec> = planner::policy::untrained::STATIC_OPTIONS.iter().map(|&p| PolicySpec::Simple(p)).collect();
    names.extend([PolicySpec::Myopic, PolicySpec::Lookahead { depth: 2 }, PolicySpec::Lookahead { depth: 3 }]);
    for spec in names {
        let policy = spec.build(&model, sensor, a.objective)?;
        let e = planner::evaluation::exact::exact(&model, &[Participant { sensor, policy: policy.as_ref() }], a.objective, a.max_nodes)?;
        others.push((spec.to_string(), e.entropy_bits));
    }
    let r = OptimalReport {
        scenario: scenario.name.clone(),
        sensor: a.sensor,
        objective: a.objective,
        entropy_bits: opt.entropy_bits,
        tree_nodes: opt.policy.len(),
        first_action: opt.policy.first_action().name().into(),
        nodes_searched: opt.nodes_searched,
        others,
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "{} sensor {} alone: Bayes-optimal {} = {:.6} bits (a tree of {} decisions, first view {}; {} filter steps searched)",
        r.scenario, r.sensor, a.objective.label(), r.entropy_bits, r.tree_nodes, r.first_action, r.nodes_searched
    );
    for (name, h) in &r.others {
        outln!("  {name:<10} {h:.6} bits  (+{:.6})", (h - r.entropy_bits).max(0.0));
    }
    Ok(ExitCode::SUCCESS)
}

fn ipg(a: &IpgArgs) -> Result<ExitCode> {
    let scenario = load(&a.scenario)?;
    let train = a.train.config(model_states(&scenario)?, a.train.objective(None))?;
    let set = match (&a.set, a.selector) {
        (Some(s), None) => parse_sensor_ids(s, &scenario)?,
        (None, Some(sel)) => {
            let k = a.k.context("--k is required with --selector")?;
            let candidates = parse_sensor_ids(&a.candidates, &scenario)?;
            planner::selection::baseline::select(&scenario, &candidates, k, sel, a.train.seed)?
        }
        _ => bail!("give exactly one of --set or --selector"),
    };
    let selector = a.selector.map(|s| s.name()).unwrap_or("fixed");
    let report = planner::selection::baseline::ipg(a.out.as_deref(), &scenario, &set, selector, &train, a.train.eval_samples, a.train.seed, reporter(a.train.quiet).as_ref())?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let e = &report.evaluation;
        outln!(
            "IPG on {} set {:?}: H = {} ± {} bits, accuracy {:.1} %, {:.2} ms per iteration",
            selector, report.set, fmt4(e.entropy_bits), fmt4(e.std_error), 100.0 * e.accuracy, report.ms_per_iteration
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn brute_force(a: &BruteForceArgs) -> Result<ExitCode> {
    let scenario = load(&a.scenario)?;
    let train = a.train.config(model_states(&scenario)?, a.train.objective(None))?;
    let candidates = parse_sensor_ids(&a.candidates, &scenario)?;
    let report = planner::selection::baseline::brute_force(&a.out, &scenario, &candidates, a.k, &train, a.train.eval_samples, a.train.seed, reporter(a.train.quiet).as_ref())?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for s in &report.sets {
            outln!("  {:?}: {} ± {} bits", s.set, fmt4(s.score.entropy_bits), fmt4(s.score.std_error));
        }
        outln!("best set {:?}: {} bits; IMAS² {:?}: {} bits", report.best_set, fmt4(report.best_entropy_bits), report.greedy_set, fmt4(report.greedy_entropy_bits));
        outln!(
            "greedy / best IPG set entropy reduction: {:.3}; greedy / best found: {:.3}",
            report.greedy_to_best_ipg_ratio, report.greedy_to_optimum_ratio
        );
    }
    Ok(ExitCode::SUCCESS)
}
