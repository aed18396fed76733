//! `imas2 experiment schedules`: the halving schedule against the paper's
//! full schedule, 5 of 9 on each paper scenario, with the same training
//! settings, and both selections compared on the same fresh episodes.
//!
//! Each plan goes into its own subdirectory (`<scenario>/full`,
//! `<scenario>/halving`) and is resumed if present.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use shared::model::Model;
use shared::run::write_atomically;
use shared::scenario::builtin;
use shared::world::{derive_seed, Estimate, Evaluation, Outcome, SeedPurpose};

use super::Budget;
use crate::plan::{load_plan, plan, plan_outcomes, PlanConfig, PlanReport, Schedule};
use crate::progress::Progress;
use crate::train::{Backend, TrainConfig};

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

/// Both schedules on one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct ScheduleComparison {
    /// Scenario.
    pub scenario: String,
    /// The paper's schedule.
    pub full: ScheduleRun,
    /// Halving.
    pub halving: ScheduleRun,
    /// Halving's objective minus full's on the same episodes, bits.
    pub halving_minus_full_bits: f64,
    /// Its paired standard error.
    pub halving_minus_full_std_error: f64,
    /// Halving's policy-gradient iterations as a fraction of full's.
    pub iteration_share: f64,
    /// Whether halving is within one paired standard error of full, or better.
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
/// the budget's best training settings, then compares them on `samples`
/// fresh episodes.
pub fn schedules(out: &Path, budget: Budget, backend: Backend, seed: u64, scenarios: &[&str], samples: usize, progress: &dyn Progress) -> Result<SchedulesReport> {
    let (train, eval_samples) = budget.best_settings();
    let train = TrainConfig { backend, ..train };
    let mut rows = Vec::new();
    for &name in scenarios {
        let scenario = builtin(name).with_context(|| format!("no built-in scenario {name}"))?;
        let model = Model::new(&scenario)?;
        let episodes_seed = derive_seed(seed, SeedPurpose::Comparison, 0);
        let mut runs = Vec::new();
        for schedule in Schedule::ALL {
            let dir = out.join(name).join(schedule.name());
            let config = PlanConfig { candidates: (0..9).collect(), k: 5, train, eval_samples, seed, refine: 0, schedule };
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
        let (halving, full) = (runs.pop().expect("two schedules"), runs.pop().expect("two schedules"));
        let d = Estimate::paired_difference(&halving.1, &full.1);
        rows.push(ScheduleComparison {
            scenario: name.into(),
            iteration_share: halving.0.policy_gradient_iterations as f64 / full.0.policy_gradient_iterations as f64,
            halving_minus_full_bits: d.mean,
            halving_minus_full_std_error: d.std_error,
            within_one_std_error: d.mean <= d.std_error,
            full: full.0,
            halving: halving.0,
        });
    }
    let markdown = markdown(budget, seed, samples, &rows);
    let report = SchedulesReport { budget, seed, samples, rows, markdown };
    write_atomically(&out.join("schedules.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomically(&out.join("schedules.md"), report.markdown.as_bytes())?;
    Ok(report)
}

fn markdown(budget: Budget, seed: u64, samples: usize, rows: &[ScheduleComparison]) -> String {
    let (train, eval) = budget.best_settings();
    let mut m = String::new();
    let _ = writeln!(m, "# Halving against the full schedule, 5 of 9\n");
    let _ = writeln!(
        m,
        "Budget `{budget:?}`: N = {} iterations of M = {} episodes, the `{}` estimator after {} iterations of imitation, \
{eval} episodes scoring candidates, seed {seed}. Both selections on the same {samples} fresh episodes; Δ = halving − full, \
with its paired standard error. Training seconds: median time per iteration × iterations, summed over candidates \
(imitation not included).\n",
        train.iterations,
        train.samples,
        train.estimator.name(),
        train.imitate_myopic
    );
    let _ = writeln!(m, "| scenario | full: set | full: H(Z\\|Y) | halving: set | halving: H(Z\\|Y) | Δ (bits) | within 1 s.e. | PG iterations full → halving | share | imitation iterations | training s |");
    let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            m,
            "| {} | {:?} | {:.4} ± {:.4} | {:?} | {:.4} ± {:.4} | {:+.4} ± {:.4} | {} | {} → {} | {:.1} % | {} → {} | {:.1} → {:.1} |",
            r.scenario,
            r.full.selected,
            r.full.evaluation.entropy_bits,
            r.full.evaluation.std_error,
            r.halving.selected,
            r.halving.evaluation.entropy_bits,
            r.halving.evaluation.std_error,
            r.halving_minus_full_bits,
            r.halving_minus_full_std_error,
            if r.within_one_std_error { "yes" } else { "no" },
            r.full.policy_gradient_iterations,
            r.halving.policy_gradient_iterations,
            100.0 * r.iteration_share,
            r.full.imitation_iterations,
            r.halving.imitation_iterations,
            r.full.training_seconds,
            r.halving.training_seconds
        );
    }
    m
}
