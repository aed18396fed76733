//! `imas2 plan-task`: one candidate of one round of a plan on Slurm, what the job arrays of
//! `imas2 plan --executor slurm` run; hidden from `--help`.

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

use crate::args::fmt4;

/// `imas2 plan-task`: one candidate of one round of a plan on Slurm (run by the array's tasks).
#[derive(Args)]
pub struct PlanTaskArgs {
    /// The plan's directory.
    #[arg(long)]
    pub dir: std::path::PathBuf,
    /// 1-based round.
    #[arg(long)]
    pub round: usize,
    /// The candidate's sensor id.
    #[arg(long)]
    pub sensor: u32,
    /// Under a halving schedule: train to this 0-based cut of the round's race, from the candidate's previous one.
    #[arg(long)]
    pub cut: Option<usize>,
}

/// Runs `imas2 plan-task`.
pub fn run(a: &PlanTaskArgs) -> Result<ExitCode> {
    let entropy = planner::execution::slurm::task::run_task(&a.dir, a.round, a.sensor, a.cut)?;
    let what = a.cut.map(|j| format!("slice to cut {j}")).unwrap_or_else(|| "checkpoint".into());
    outln!("round {}, sensor {}: {what} written, {} bits on the round's evaluation episodes", a.round, a.sensor, fmt4(entropy));
    Ok(ExitCode::SUCCESS)
}
