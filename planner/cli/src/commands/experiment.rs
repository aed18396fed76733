//! `imas2 experiment`: the paper's experiments on our reconstruction.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Subcommand};
use planner::experiment::schedules::{schedules, SCENARIOS};
use planner::experiment::Budget;

use crate::args::{choice, with_threads, BackendArgs};
use crate::progress::reporter;

/// What every experiment takes.
#[derive(Args)]
pub struct ExperimentArgs {
    /// Output directory; the experiment's runs go into subdirectories and are resumed if present.
    #[arg(long)]
    out: std::path::PathBuf,
    /// `quick` (minutes) or `paper` (N = 1000, M = 100).
    #[arg(long, value_parser = choice::<Budget>(), default_value = "quick")]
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
}

#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Table 1 and the entropy-vs-sensors study, as markdown and JSON, beside the paper's numbers (the
    /// paper's training: its estimator, random starts, the full schedule).
    Paper {
        #[command(flatten)]
        common: ExperimentArgs,
    },
    /// `plan --schedule halving` and `halving-warm` against the full schedule, 5 of 9 on every paper
    /// scenario with the budget's default training, paired on the same fresh episodes, as markdown and JSON.
    Schedules {
        #[command(flatten)]
        common: ExperimentArgs,
        /// Scenarios, comma-separated (default: the four paper scenarios).
        #[arg(long, value_delimiter = ',')]
        scenarios: Vec<String>,
        /// Episodes of the paired comparison.
        #[arg(long, default_value_t = 8000)]
        samples: usize,
    },
}

/// Runs `imas2 experiment …`.
pub fn run(command: ExperimentCommand) -> Result<ExitCode> {
    match command {
        ExperimentCommand::Paper { common: ExperimentArgs { out, budget, seed, threads, backend, quiet } } => with_threads(threads, || {
            let report = planner::experiment::paper(&out, budget, backend.backend()?, seed, reporter(quiet).as_ref())?;
            out!("{}", report.markdown);
            eprintln!("wrote {}/experiment.md and experiment.json", out.display());
            Ok(ExitCode::SUCCESS)
        }),
        ExperimentCommand::Schedules { common: ExperimentArgs { out, budget, seed, threads, backend, quiet }, scenarios, samples } => with_threads(threads, || {
            if samples < 2 {
                anyhow::bail!("--samples must be at least 2");
            }
            let names: Vec<&str> = if scenarios.is_empty() { SCENARIOS.to_vec() } else { scenarios.iter().map(String::as_str).collect() };
            let report = schedules(&out, budget, backend.backend()?, seed, &names, samples, reporter(quiet).as_ref())?;
            out!("{}", report.markdown);
            eprintln!("wrote {}/schedules.md and schedules.json", out.display());
            Ok(ExitCode::SUCCESS)
        }),
    }
}
