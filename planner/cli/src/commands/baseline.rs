//! `imas2 baseline`: independent policy gradient on one set, and brute force over all sets.

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use planner::baseline::Selector;
use planner::scenarios::{load, parse_sensor_ids};

use crate::args::{choice, fmt4, with_threads, TrainArgs};
use crate::progress::reporter;

#[derive(Subcommand)]
pub enum BaselineCommand {
    /// Independent policy gradient: train all policies of one set at once.
    Ipg(IpgArgs),
    /// IPG on every k-subset of the candidates; the best found, and the greedy/optimum ratio.
    BruteForce(BruteForceArgs),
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
    }
}

fn ipg(a: &IpgArgs) -> Result<ExitCode> {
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
    let selector = a.selector.map(|s| s.name()).unwrap_or("fixed");
    let report = planner::baseline::ipg(a.out.as_deref(), &scenario, &set, selector, &train, a.train.eval_samples, a.train.seed, reporter(a.train.quiet).as_ref())?;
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

fn brute_force(a: &BruteForceArgs) -> Result<ExitCode> {
    let train = a.train.config()?;
    let scenario = load(&a.scenario)?;
    let candidates = parse_sensor_ids(&a.candidates, &scenario)?;
    let report = planner::baseline::brute_force(&a.out, &scenario, &candidates, a.k, &train, a.train.eval_samples, a.train.seed, reporter(a.train.quiet).as_ref())?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for s in &report.sets {
            println!("  {:?}: {} ± {} bits", s.set, fmt4(s.score.entropy_bits), fmt4(s.score.std_error));
        }
        println!("best set {:?}: {} bits; IMAS² {:?}: {} bits", report.best_set, fmt4(report.best_entropy_bits), report.greedy_set, fmt4(report.greedy_entropy_bits));
        println!(
            "greedy / best IPG set entropy reduction: {:.3}; greedy / best found: {:.3}",
            report.greedy_to_best_ipg_ratio, report.greedy_to_optimum_ratio
        );
    }
    Ok(ExitCode::SUCCESS)
}
