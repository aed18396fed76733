//! `imas2 analyze`: empirical checks of the paper's set-function properties.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Subcommand;
use planner::policy::SimplePolicy;
use planner::scenarios::{load, parse_sensor_ids};
use shared::model::Model;

use crate::args::{with_threads, CommonEval};

#[derive(Subcommand)]
pub enum AnalyzeCommand {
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

/// Runs `imas2 analyze …`.
pub fn run(command: AnalyzeCommand) -> Result<ExitCode> {
    let AnalyzeCommand::Submodularity { common, candidates, policy, max_set_size } = command;
            with_threads(common.threads, || {
                let scenario = load(common.scenario.as_deref().context("--scenario is required")?)?;
                let model = Model::new(&scenario)?;
                let ids = parse_sensor_ids(&candidates, &scenario)?;
                let policy = policy.build();
                let started = Instant::now();
                let report = planner::evaluation::analysis::diminishing_gains(
                    &model,
                    &ids,
                    policy.as_ref(),
                    common.chosen_objective(),
                    max_set_size,
                    common.samples,
                    common.seed,
                )?;
                if common.json {
                    outln!("{}", serde_json::to_string_pretty(&report)?);
                } else {
                    outln!(
                        "{}: {} triples (U, j, k) with |U|+2 <= {}, objective {:?}, policy {}, {} episodes each",
                        scenario.name, report.triples, max_set_size, common.chosen_objective(), policy.describe(), common.samples
                    );
                    outln!(
                        "gain of j grew when k joined U: {} triples ({} by more than 3 standard errors); largest growth {:.5} bits",
                        report.increased, report.significant, report.max_excess_bits
                    );
                    for v in &report.worst {
                        outln!(
                            "  U = {:?}, j = {}, k = {}: +{:.5} ± {:.5} bits",
                            v.base, v.sensor, v.added, v.excess_bits, v.std_error
                        );
                    }
                    eprintln!("({:.1} s)", started.elapsed().as_secs_f64());
                }
                Ok(ExitCode::SUCCESS)
            })
}
