//! `imas2 experiment schedules`: the halving schedules against the paper's
//! full schedule, 5 of 9 on each paper scenario, with the same training
//! settings, and every selection compared with full's on the same fresh
//! episodes.
//!
//! Each plan goes into its own subdirectory (`<scenario>/<schedule>`) and is
//! resumed if present.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use shared::model::Model;
use shared::run::write_atomically;
use shared::scenario::builtin;
use shared::world::{derive_seed, Estimate, Evaluation, Outcome, SeedPurpose};

use super::Budget;
use crate::selection::plan::{load_plan, plan, plan_outcomes};
use crate::selection::config::{PlanConfig, Schedule};
use crate::selection::report::PlanReport;
use crate::progress::Progress;
use crate::training::config::{Backend, TrainConfig};

/// The scenarios compared, in order.
pub const SCENARIOS: [&str; 4] = ["paper-stoch-large", "paper-det-small", "paper-stoch-small", "paper-det-large"];

/// One plan of the comparison.
#[derive(Clone, Debug, Serialize)]
pub struct ScheduleRun {
    /// Schedule.
    pub schedule: Schedule,
    /// Selected sensors.
    pub selected: Vec<u32>,
    /// The selection on the comparison's episodes.
    pub evaluation: Evaluation,
    /// Policy-gradient iterations over all candidates and rounds.
    pub policy_gradient_iterations: usize,
    /// Imitation iterations before them.
    pub imitation_iterations: usize,
    /// Sum over candidates of median time per iteration × iterations, s (not deterministic).
    pub training_seconds: f64,
}

/// Every schedule on one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct ScheduleComparison {
    /// Scenario.
    pub scenario: String,
    /// The paper's schedule.
    pub full: ScheduleRun,
    /// Every other schedule against it.
    pub others: Vec<AgainstFull>,
}

/// A schedule against the full one on the same scenario.
#[derive(Clone, Debug, Serialize)]
pub struct AgainstFull {
    /// The schedule's plan.
    pub run: ScheduleRun,
    /// Its objective minus full's on the same episodes, bits.
    pub minus_full_bits: f64,
    /// Its paired standard error.
    pub minus_full_std_error: f64,
    /// Its policy-gradient iterations as a fraction of full's.
    pub iteration_share: f64,
    /// Whether it is within one paired standard error of full, or better.
    pub within_one_std_error: bool,
}

/// The whole comparison.
#[derive(Clone, Debug, Serialize)]
pub struct SchedulesReport {
    /// Budget.
    pub budget: Budget,
    /// Seed.
    pub seed: u64,
    /// Episodes of the paired comparison.
    pub samples: usize,
    /// One row per scenario.
    pub rows: Vec<ScheduleComparison>,
    /// The report as markdown.
    #[serde(skip)]
    pub markdown: String,
}

/// Plans 5 of 9 on each of `scenarios` under both schedules into `out`, with
/// the budget's policy-gradient training settings, then compares them on `samples`
/// fresh episodes.
pub fn schedules(out: &Path, budget: Budget, backend: Backend, seed: u64, scenarios: &[&str], samples: usize, progress: &dyn Progress) -> Result<SchedulesReport> {
    let (train, eval_samples) = budget.gradient_settings();
    let train = TrainConfig { backend, ..train };
    // Every name is checked before anything is trained.
    let scenarios: Vec<(&str, shared::scenario::Scenario)> =
        scenarios.iter().map(|&name| Ok((name, builtin(name).with_context(|| format!("--scenarios: no built-in scenario {name}"))?))).collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (name, scenario) in scenarios {
        let model = Model::new(&scenario)?;
        let episodes_seed = derive_seed(seed, SeedPurpose::Comparison, 0);
        let mut runs = Vec::new();
        for schedule in Schedule::ALL {
            let dir = out.join(name).join(schedule.name());
            let config = PlanConfig { candidates: (0..9).collect(), k: 5, train, eval_samples, seed, refine: 0, schedule, lazy_margin_bits: None, shortlist: None };
            let report: PlanReport = plan(&dir, &scenario, &config, true, progress)?;
            let (_, _, policies) = load_plan(&dir)?;
            let outcomes = plan_outcomes(&model, &policies, report.objective, samples, episodes_seed)?;
            let run = ScheduleRun {
                schedule,
                selected: report.selected.clone(),
                evaluation: Evaluation::from_outcomes(&model, report.objective, &outcomes),
                policy_gradient_iterations: report.policy_gradient_iterations(),
                imitation_iterations: report.imitation_iterations(),
                training_seconds: report.training_seconds(),
            };
            runs.push((run, Outcome::entropies(&outcomes)));
        }
        let (full, full_entropies) = runs.remove(0);
        let others = runs
            .into_iter()
            .map(|(run, entropies)| {
                let d = Estimate::paired_difference(&entropies, &full_entropies);
                AgainstFull {
                    iteration_share: run.policy_gradient_iterations as f64 / full.policy_gradient_iterations as f64,
                    minus_full_bits: d.mean,
                    minus_full_std_error: d.std_error,
                    within_one_std_error: d.mean <= d.std_error,
                    run,
                }
            })
            .collect();
        rows.push(ScheduleComparison { scenario: name.into(), full, others });
    }
    let markdown = markdown(budget, seed, samples, &rows);
    let report = SchedulesReport { budget, seed, samples, rows, markdown };
    write_atomically(&out.join("schedules.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomically(&out.join("schedules.md"), report.markdown.as_bytes())?;
    Ok(report)
}

fn markdown(budget: Budget, seed: u64, samples: usize, rows: &[ScheduleComparison]) -> String {
    let (train, eval) = budget.gradient_settings();
    let mut m = String::new();
    let _ = writeln!(m, "# Halving against the full schedule, 5 of 9\n");
    let _ = writeln!(
        m,
        "Budget `{budget:?}`: N = {} iterations of M = {} episodes, the `{}` estimator after {} iterations of imitation \
(the myopic policy smoothed by {}), {eval} episodes scoring candidates, seed {seed}. Every selection on the same {samples} fresh episodes; Δ = this schedule − full, \
with its paired standard error. Training seconds: median time per iteration × iterations, summed over candidates \
(imitation not included).\n",
        train.iterations,
        train.samples,
        train.estimator.name(),
        train.imitate_myopic,
        train.imitation_smoothing
    );
    let _ = writeln!(m, "| scenario | schedule | set | H(Z\\|Y) | Δ vs full (bits) | within 1 s.e. | PG iterations | share | training s |");
    let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let f = &r.full;
        let _ = writeln!(
            m,
            "| {} | full | {:?} | {:.4} ± {:.4} | — | — | {} | 100 % | {:.1} |",
            r.scenario, f.selected, f.evaluation.entropy_bits, f.evaluation.std_error, f.policy_gradient_iterations, f.training_seconds
        );
        for o in &r.others {
            let e = &o.run.evaluation;
            let _ = writeln!(
                m,
                "| {} | {} | {:?} | {:.4} ± {:.4} | {:+.4} ± {:.4} | {} | {} | {:.1} % | {:.1} |",
                r.scenario,
                o.run.schedule.name(),
                o.run.selected,
                e.entropy_bits,
                e.std_error,
                o.minus_full_bits,
                o.minus_full_std_error,
                if o.within_one_std_error { "yes" } else { "no" },
                o.run.policy_gradient_iterations,
                100.0 * o.iteration_share,
                o.run.training_seconds
            );
        }
    }
    let _ = writeln!(m, "\nImitation iterations (every schedule): {} per candidate, {} in all.", train.imitate_myopic, 9 * train.imitate_myopic);
    m
}
