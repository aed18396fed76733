//! `imas2 distill`: every selected LSTM policy into a finite-state controller blob.

use std::process::ExitCode;

use anyhow::{bail, Result};
use clap::Args;

use crate::args::with_threads;

#[derive(Args)]
pub struct DistillArgs {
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
    /// Worker threads, at most 1024 (default: all cores).
    #[arg(long, value_parser = crate::args::count(1..=crate::args::MAX_THREADS))]
    threads: Option<usize>,
    /// Print fidelity.json.
    #[arg(long)]
    json: bool,
}

/// Runs `imas2 distill`.
pub fn run(a: &DistillArgs) -> Result<ExitCode> {
    with_threads(a.threads, || {
        let config = planner::distill::DistillConfig { max_nodes: a.max_nodes, max_classes: a.max_classes, rollouts: a.rollouts, seed: a.seed };
        // The blob format counts nodes and classes in one byte each.
        for (option, value) in [("--max-nodes", a.max_nodes), ("--max-classes", a.max_classes)] {
            if !(1..=255).contains(&value) {
                bail!("{option} {value}: must be 1 to 255 (the blob format counts them in one byte)");
            }
        }
        if a.rollouts == 0 {
            bail!("--rollouts must be at least 1");
        }
        if a.eval_samples < 2 {
            bail!("--eval-samples {}: must be at least 2 (a standard error needs two episodes)", a.eval_samples);
        }
        let r = planner::distill::distill_plan(&a.plan, &config, a.eval_samples, a.seed)?;
        if a.json {
            outln!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            for s in &r.sensors {
                outln!(
                    "sensor {}: {} nodes, {} classes, {} bytes; action agreement {:.1} %, mean TV {:.3}  -> {}",
                    s.sensor, s.nodes, s.classes, s.bytes, 100.0 * s.actions.argmax_agreement, s.actions.mean_total_variation, s.blob
                );
            }
            outln!(
                "plan ({} episodes): LSTM {:.4} ± {:.4} bits ({:.1} %), FSC {:.4} ± {:.4} bits ({:.1} %); ΔH = {:+.4} ± {:.4} bits",
                r.samples, r.lstm.entropy_bits, r.lstm.std_error, 100.0 * r.lstm.accuracy, r.fsc.entropy_bits, r.fsc.std_error, 100.0 * r.fsc.accuracy, r.delta_entropy_bits, r.delta_std_error
            );
        }
        Ok(ExitCode::SUCCESS)
    })
}
