//! `imas2 plan`: IMAS² greedy selection with a trained policy per candidate.

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use planner::selection::config::{PlanConfig, Schedule};
use planner::execution::slurm::SlurmOptions;
use planner::execution::{Executor, Local};
use shared::ViewAction;

use crate::args::{choice, fmt4, SelectionArgs, ShortlistArg, TrainArgs};
use crate::progress::reporter;

#[derive(Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub selection: SelectionArgs,
    /// Continue an interrupted run in --out from its checkpoints.
    #[arg(long, help_heading = "Selection")]
    pub resume: bool,
    /// Passes of block-coordinate refinement after the greedy rounds [default: 1 under the imitation
    /// recipe, else 0; with --resume, the plan's].
    #[arg(long, help_heading = "Selection")]
    pub refine: Option<usize>,
    /// How each round trains its candidates: `full` (the paper's), `halving` or `halving-warm`
    /// (successive halving; docs/guide/schedules.md).
    #[arg(long, value_parser = choice::<Schedule>(), default_value = "full", help_heading = "Schedule")]
    pub schedule: Schedule,
    /// Under a halving schedule, skip candidates whose last gain is below the best confirmed one by
    /// more than MARGIN bits (a heuristic; local executor only).
    #[arg(long, value_name = "MARGIN", allow_negative_numbers = true, help_heading = "Schedule")]
    pub lazy: Option<f64>,
    /// Train only the K remaining candidates whose untrained myopic policy scores best, or `all`
    /// [default: 8 above 1000 states under the imitation recipe, else all].
    #[arg(long, value_name = "K|all", value_parser = ShortlistArg::parse, help_heading = "Schedule")]
    pub shortlist: Option<ShortlistArg>,
    #[command(flatten)]
    pub executor: ExecutorArgs,
    #[command(flatten)]
    pub train: TrainArgs,
    /// Print plan.json instead of a summary.
    #[arg(long, help_heading = "Output")]
    pub json: bool,
}

/// Where the candidates of each round are trained.
#[derive(Args)]
#[command(next_help_heading = "Executor")]
pub struct ExecutorArgs {
    /// Where candidates train: `local` or `slurm` (a job array per round; docs/guide/slurm.md). The
    /// plan is the same.
    #[arg(long, value_enum, default_value = "local")]
    pub executor: ExecutorKind,
    /// Slurm partition of the arrays (default: the cluster's default partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// A further sbatch argument, e.g. `--sbatch-arg=--time=02:00:00`; repeat for several.
    #[arg(long = "sbatch-arg", allow_hyphen_values = true, value_name = "ARG")]
    pub sbatch_args: Vec<String>,
    /// At most this many tasks of a round at once (the array's `%N` throttle).
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Times a failed or cancelled task is submitted again before the plan stops.
    #[arg(long, default_value_t = 2)]
    pub retries: usize,
    /// Seconds between two polls of squeue.
    #[arg(long, default_value_t = 1.0, hide = true)]
    pub poll_seconds: f64,
}

/// `--executor`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExecutorKind {
    /// In this process.
    Local,
    /// A Slurm job array per round.
    Slurm,
}

impl ExecutorArgs {
    /// The executor, refusing Slurm options without `--executor slurm`.
    pub fn executor(&self) -> Result<Box<dyn Executor>> {
        if self.executor == ExecutorKind::Local {
            let given = [(self.partition.is_some(), "--partition"), (!self.sbatch_args.is_empty(), "--sbatch-arg"), (self.max_parallel.is_some(), "--max-parallel")];
            if let Some((_, name)) = given.iter().find(|g| g.0) {
                anyhow::bail!("{name} applies to --executor slurm only");
            }
            return Ok(Box::new(Local));
        }
        if !(self.poll_seconds > 0.0 && self.poll_seconds.is_finite()) {
            anyhow::bail!("--poll-seconds must be a positive number of seconds");
        }
        let binary = std::env::current_exe().map_err(|e| anyhow::anyhow!("--executor slurm: where this binary is: {e}"))?;
        let mut options = SlurmOptions::new(binary);
        options.partition = self.partition.clone();
        options.sbatch_args = self.sbatch_args.clone();
        options.max_parallel = self.max_parallel;
        options.retries = self.retries;
        options.poll = std::time::Duration::from_secs_f64(self.poll_seconds);
        Ok(Box::new(options))
    }
}

/// Refuses a plan whose training pool, evaluation pools and networks would not fit in the machine's
/// memory, before any of them is made.
pub fn check_plan_memory(scenario: &shared::scenario::Scenario, config: &PlanConfig) -> Result<()> {
    let t = &config.train;
    let horizon = scenario.horizon as f64;
    let frozen = config.k.saturating_sub(1);
    // The evaluation pools are held whole; the training episodes as much as they fit.
    let training = planner::training::episodes::Episodes::resident_estimate(scenario.horizon as usize, frozen, t.iterations.saturating_mul(t.samples), t.samples);
    let pools = training + 3.0 * config.eval_samples as f64 * planner::training::episodes::Episodes::bytes_per_episode(scenario.horizon as usize, frozen);
    // Per network: its parameters, gradient and Adam's two moments (f32); per candidate trained at once:
    // the batch's trace (gates, cell and hidden state per step), once per view for the counterfactual
    // estimator (the episode and its branches through the other views); the head has a row per view.
    let (h, e, views) = (t.hidden as f64, t.embedding as f64, ViewAction::COUNT as f64);
    let parameters = 4.0 * h * (e + h + 2.0) + views * h + views + 64.0 * e;
    let networks = config.candidates.len() as f64 * parameters * 4.0 * 4.0;
    let at_once = (config.candidates.len().min(rayon::current_num_threads())) as f64;
    let traces = at_once * views * t.samples.max(200) as f64 * horizon * 6.0 * h * 4.0;
    crate::args::check_memory(
        &format!("--iterations {} × --samples {}, --eval-samples {}, --hidden {}, --embedding {}", t.iterations, t.samples, config.eval_samples, t.hidden, t.embedding),
        pools + networks + traces,
    )
}

/// Runs `imas2 plan`.
pub fn run(a: &PlanArgs) -> Result<ExitCode> {
    let (scenario, candidates) = a.selection.resolve()?;
    let model = shared::model::Model::new(&scenario)?;
    let states = model.state_count();
    let recorded = if a.resume { planner::selection::plan::recorded_config(&a.selection.out)? } else { None };
    let objective = a.train.objective(recorded.as_ref().map(|c| c.train.objective));
    let train = a.train.config(states, objective)?;
    let defaults = a.train.training.defaults(states, objective);
    let refine = a.refine.or(recorded.as_ref().map(|c| c.refine)).unwrap_or(defaults.refine);
    let shortlist = ShortlistArg::resolve(a.shortlist, recorded.as_ref(), defaults.shortlist);
    let config = PlanConfig { candidates, k: a.selection.k, train, eval_samples: a.train.eval_samples, seed: a.train.seed, refine, schedule: a.schedule, lazy_margin_bits: a.lazy, shortlist };
    let executor = a.executor.executor()?;
    check_plan_memory(&scenario, &config)?;
    let report = planner::selection::plan::plan_on(executor.as_ref(), &a.selection.out, &scenario, &model, &config, a.resume, reporter(a.train.quiet).as_ref())?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let what = report.objective.label();
    outln!("scenario {}: selected {:?} from {:?} ({} bits with no sensor)", report.scenario, report.selected, report.candidates, fmt4(report.prior_entropy_bits));
    for p in &report.placements {
        let views: Vec<String> = p.views.iter().map(|v| format!("{} {}-{}°", v.view, v.from_deg, v.to_deg)).collect();
        outln!("  sensor {} at ({:.3}, {:.3}) m, cell [{}, {}]; views {}", p.sensor, p.x_m, p.y_m, p.cell[0], p.cell[1], views.join(", "));
    }
    for r in &report.rounds {
        // A candidate that left a halving race shows the iterations it had.
        let others: Vec<String> = r
            .candidates
            .iter()
            .map(|c| match (c.dropped.is_some(), c.iterations) {
                (true, Some(n)) => format!("{}:{}@{n}", c.sensor, fmt4(c.entropy_bits)),
                _ => format!("{}:{}", c.sensor, fmt4(c.entropy_bits)),
            })
            .collect();
        let held_out = r.held_out.map(|e| format!(" (held out: {} ± {})", fmt4(e.mean), fmt4(e.std_error))).unwrap_or_default();
        let skipped = if r.skipped.is_empty() { String::new() } else { format!(" skipped {:?}", r.skipped.iter().map(|s| s.sensor).collect::<Vec<u32>>()) };
        let screened = r.screening.iter().filter(|s| !s.shortlisted).count();
        let skipped = if screened == 0 { skipped } else { format!("{skipped} ({screened} left out by the shortlist)") };
        outln!("  round {}: sensor {} -> {what} = {} bits{held_out}, gain {} bits   [{}]{skipped}", r.round, r.chosen, fmt4(r.entropy_bits), fmt4(r.gain_bits), others.join(" "));
    }
    for r in &report.refinement {
        outln!(
            "  refine pass {}: sensor {} {} -> {} bits, {}",
            r.pass,
            r.sensor,
            fmt4(r.before_bits),
            fmt4(r.after_bits),
            if r.accepted { "kept" } else { "dropped (no better)" }
        );
    }
    if let Some(sharp) = &report.sharpening {
        outln!("  {}", planner::selection::sharpen::describe(sharp));
    }
    let cert = &report.certificate;
    if !cert.held_out_gains.is_empty() {
        let gains: Vec<String> = cert.held_out_gains.iter().map(|g| format!("{} ± {}", fmt4(g.mean), fmt4(g.std_error))).collect();
        outln!("  held-out gains (common episodes, paired): {}; Prop. 1 (gains do not increase) on them: {}", gains.join(", "), cert.non_increasing_verdict);
    }
    outln!("  certificate: {}", cert.statement);
    let e = &report.evaluation;
    outln!(
        "final evaluation ({} episodes): {what} = {} ± {} bits, accuracy {:.1} %",
        e.samples, fmt4(e.entropy_bits), fmt4(e.std_error), 100.0 * e.accuracy
    );
    if let Some(c) = &report.comparison {
        outln!("the same sensors on the final evaluation's episodes (trained − this, paired; pooled: every sensor on all the set's observations, a reference no decentralised policy has; every-view: each sensor through all four views at once, a bound no policy of these sensors goes below):");
        for r in &c.rows {
            let label = if r.untrained() == Some(planner::policy::untrained::UntrainedRow::BestStatic) { format!("best static [{}]", c.assignment.join(", ")) } else { r.policy.clone() };
            let (d, se) = (r.minus_trained_bits.unwrap_or(0.0), r.minus_trained_std_error.unwrap_or(0.0));
            // No difference prints as +0, not −0.
            outln!("  {label:<48} {} ± {} bits   {:+.4} ± {:.4}", fmt4(r.score.entropy_bits), fmt4(r.score.std_error), 0.0 - d, se);
        }
    }
    outln!(
        "{} policy-gradient iterations, {:.2} ms per iteration (median), {:.1} s wall; plan in {}",
        report.policy_gradient_iterations(),
        report.ms_per_iteration,
        report.wall_seconds,
        a.selection.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
