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
    /// Nodes per controller, at most; with --max-classes a fixed size (by default the size is chosen:
    /// the smallest that keeps the trained quality within --max-delta-bits and --max-blob-bytes).
    #[arg(long)]
    max_nodes: Option<usize>,
    /// Observation classes per controller, at most (a fixed size, as --max-nodes).
    #[arg(long)]
    max_classes: Option<usize>,
    /// When the size is chosen: the most the blobs may lose against the trained LSTMs, bits (paired, held out).
    #[arg(long, default_value_t = planner::deployment::distill::DEFAULT_MAX_DELTA_BITS)]
    max_delta_bits: f64,
    /// When the size is chosen: the largest blob accepted, bytes.
    #[arg(long, default_value_t = planner::deployment::distill::DEFAULT_MAX_BLOB_BYTES)]
    max_blob_bytes: usize,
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
        // The blob format counts nodes and classes in one byte each.
        for (option, value) in [("--max-nodes", a.max_nodes), ("--max-classes", a.max_classes)] {
            if let Some(value) = value.filter(|v| !(1..=255).contains(v)) {
                bail!("{option} {value}: must be 1 to 255 (the blob format counts them in one byte)");
            }
        }
        if !(a.max_delta_bits.is_finite() && a.max_delta_bits >= 0.0) {
            bail!("--max-delta-bits {}: must be a finite number of bits, at least 0", a.max_delta_bits);
        }
        if a.rollouts == 0 {
            bail!("--rollouts must be at least 1");
        }
        if a.eval_samples < 2 {
            bail!("--eval-samples {}: must be at least 2 (a standard error needs two episodes)", a.eval_samples);
        }
        let r = match (a.max_nodes, a.max_classes) {
            (None, None) => {
                let goal = planner::deployment::distill::SizeGoal { max_delta_bits: a.max_delta_bits, max_blob_bytes: a.max_blob_bytes, rollouts: a.rollouts, seed: a.seed };
                planner::deployment::distill::distill_plan_sized(&a.plan, &goal, a.eval_samples, a.seed, crate::progress::reporter(false).as_ref())?
            }
            (nodes, classes) => {
                let config = planner::deployment::distill::DistillConfig { max_nodes: nodes.unwrap_or(32), max_classes: classes.unwrap_or(32), rollouts: a.rollouts, seed: a.seed };
                planner::deployment::distill::distill_plan(&a.plan, &config, a.eval_samples, a.seed)?
            }
        };
        if a.json {
            outln!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            for s in &r.sensors {
                let beside = s.delta_beside_trained.map(|d| format!("; ΔH beside the others' LSTMs {:+.4} ± {:.4}", d.mean, d.std_error)).unwrap_or_default();
                outln!(
                    "sensor {}: {} nodes, {} classes, {} bytes; action agreement {:.1} %, mean TV {:.3}{beside}  -> {}",
                    s.sensor, s.nodes, s.classes, s.bytes, 100.0 * s.actions.argmax_agreement, s.actions.mean_total_variation, s.blob
                );
                if let Some(h) = &s.held_view {
                    outln!("  {}", held_view_words(h));
                }
            }
            outln!(
                "plan ({} episodes): LSTM {:.4} ± {:.4} bits ({:.1} %), FSC {:.4} ± {:.4} bits ({:.1} %); ΔH = {:+.4} ± {:.4} bits",
                r.samples, r.lstm.entropy_bits, r.lstm.std_error, 100.0 * r.lstm.accuracy, r.fsc.entropy_bits, r.fsc.std_error, 100.0 * r.fsc.accuracy, r.delta_entropy_bits, r.delta_std_error
            );
            print_choice(&r)?;
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// Why a sensor plays its static policy (holds one view, or sweeps), in words.
pub fn held_view_words(h: &planner::deployment::distill::HeldView) -> String {
    format!(
        "plays {} (its policy in the best static assignment) instead of its distilled controller of {} nodes, {} classes, {} bytes, which lost {:+.4} ± {:.4} beside the others' LSTMs; static − distilled {:+.4} ± {:.4}",
        h.policy_words(),
        h.distilled_nodes,
        h.distilled_classes,
        h.distilled_bytes,
        h.distilled_beside_trained.mean,
        h.distilled_beside_trained.std_error,
        h.held_minus_distilled.mean,
        h.held_minus_distilled.std_error
    )
}

/// The size choice and the comparison with the best static assignment, when made.
pub fn print_choice(r: &planner::deployment::distill::FidelityReport) -> Result<()> {
    if let (Some(s), Some((d, se))) = (&r.best_static, r.minus_best_static) {
        let fsc_minus_static = shared::world::Estimate { mean: d, std_error: se, samples: 0 };
        let verdict = if fsc_minus_static.clearly_positive() { "worse than" } else if fsc_minus_static.clearly_negative() { "better than" } else { "level with" };
        outln!("  against the best static assignment of the same sensors: {:.4} ± {:.4} bits; FSC − static {d:+.4} ± {se:.4}: {verdict} it", s.entropy_bits, s.std_error);
    }
    if let Some(c) = &r.size_choice {
        outln!("  size: {}", c.verdict);
        if !c.met {
            eprintln!("warning: the distilled controllers miss their goal: {}", c.verdict);
        }
    }
    Ok(())
}
