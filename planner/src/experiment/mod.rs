//! `imas2 experiment paper`: the paper's Table 1 and entropy-vs-sensors study
//! on our reconstruction, with the paper's numbers beside ours.
//!
//! Every run goes into its own subdirectory and is resumed if present, so an
//! interrupted experiment continues where it stopped.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use serde::Serialize;
use shared::run::write_atomically;
use shared::scenario::builtin;
use shared::world::Objective;

use crate::policy::untrained::{Row, UntrainedRow};
use crate::selection::baseline::{ipg, select, BaselineReport, Selector};
use crate::training::lstm::Lstm;
use crate::selection::plan::{load_plan, plan, plan_outcomes};
use crate::selection::config::{PlanConfig, Schedule};
use crate::selection::report::PlanReport;
use crate::training::weights;
use shared::run::RunDir;
use shared::world::{derive_seed, Estimate, Outcome, SeedPurpose};
use crate::progress::Progress;
use crate::training::config::{default_hidden, Backend, Estimator, TrainConfig, Training, DEFAULT_IMITATION, DEFAULT_IMITATION_SMOOTHING};

pub mod schedules;

/// How much training each run gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Budget {
    /// N = 100 iterations of M = 50 episodes, 1000 evaluation episodes: minutes on two cores.
    Quick,
    /// The paper's N = 1000, M = 100; 2000 evaluation episodes.
    Paper,
}

impl Budget {
    /// Every budget.
    pub const ALL: [Budget; 2] = [Budget::Quick, Budget::Paper];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Budget::Quick => "quick",
            Budget::Paper => "paper",
        }
    }

    /// Training settings and evaluation episodes, with the paper's
    /// estimator and no warm start: what `experiment paper` reproduces.
    pub fn settings(self) -> (TrainConfig, usize) {
        let paper = TrainConfig::paper(Objective::Type, Estimator::Paper);
        match self {
            Budget::Quick => (TrainConfig { iterations: 100, samples: 50, ..paper }, 1000),
            Budget::Paper => (paper, 2000),
        }
    }

    /// The same budget with the policy-gradient training: the counterfactual estimator after a warm
    /// start by imitation of the smoothed myopic policy (100 iterations at
    /// [`QUICK_IMITATION_LEARNING_RATE`] for the quick budget, 300 at the training's rate for the
    /// paper's; [`Training::Gradient`]).
    pub fn gradient_settings(self) -> (TrainConfig, usize) {
        let (train, eval) = self.settings();
        let (imitate_myopic, imitation_learning_rate) = match self {
            Budget::Quick => (100, Some(QUICK_IMITATION_LEARNING_RATE)),
            Budget::Paper => (DEFAULT_IMITATION, None),
        };
        (TrainConfig { estimator: Estimator::Counterfactual, imitate_myopic, imitation_learning_rate, imitation_smoothing: DEFAULT_IMITATION_SMOOTHING, ..train }, eval)
    }

    /// The same budget with the measured best training for `objective` on a model of `states` states
    /// (`imas2 run`):
    /// the quick budget's is [`gradient_settings`](Self::gradient_settings), so that its report shows
    /// the policy gradient train; the paper budget's is [`Training::Auto`]'s, with the counterfactual
    /// estimator. Either has the hidden width of the model's size ([`default_hidden`]).
    pub fn best_settings(self, states: usize, objective: Objective) -> (TrainConfig, usize) {
        let (train, eval) = self.gradient_settings();
        let train = TrainConfig { hidden: default_hidden(states), objective, ..train };
        if self == Budget::Quick {
            return (train, eval);
        }
        let d = Training::Auto.defaults(states, objective);
        (TrainConfig { teacher: d.teacher, imitate_myopic: d.imitate_myopic, imitation_smoothing: d.imitation_smoothing, iterations: d.iterations, ..train }, eval)
    }
}

/// The quick budget's imitation learning rate. Its 100 imitation iterations at the training's 0.001
/// took the first sensor's network from 0.750 to 0.722 bits alone (its warm-start curve), short of the
/// 0.70 of the myopic policy it imitates; at 0.01 to 0.688, and the quick plans of seeds 1, 2 and 3
/// were 0.0114 ± 0.0010, 0.0129 ± 0.0014 and 0.0069 ± 0.0008 bits better, paired on 20,000 fresh
/// episodes (docs/results/policy-quality.md).
pub const QUICK_IMITATION_LEARNING_RATE: f32 = 0.01;

/// The schedule `imas2 run` plans with: on the four paper scenarios and two seeds with the default training,
/// halving's selections were full's in six runs, better in one and worse by 0.0015 bits in one, with a
/// quarter of the policy-gradient iterations (docs/results/schedules.md).
pub const BEST_SCHEDULE: Schedule = Schedule::Halving;

/// Table 1 of the paper: stochastic dynamics, large range, 5 of 9.
const PAPER_TABLE1: [(&str, f64, f64, f64); 4] = [
    ("IMAS²", 0.493, 0.860, 1.58),
    ("Fixed set {1,3,5,6,7}, IPG", 0.525, 0.755, 7.62),
    ("Random set, IPG", 0.558, 0.707, 7.63),
    ("Visibility set, IPG", 0.502, 0.841, 7.63),
];

/// The sets of the paper's IPG rows of Table 1 (its random and visibility selections are given in its text).
const PAPER_SETS: [(&str, [u32; 5]); 3] = [("fixed", [1, 3, 5, 6, 7]), ("paper-random", [8, 5, 4, 6, 1]), ("paper-visibility", [0, 2, 4, 5, 8])];

/// The paper's entropy with 3 and 5 sensors (section 5, figures 3b and 3c).
fn paper_study(scenario: &str) -> (f64, f64) {
    match scenario {
        "paper-det-small" => (0.53, 0.32),
        "paper-stoch-small" => (0.70, 0.48),
        "paper-det-large" => (0.32, 0.09),
        _ => (0.43, 0.24),
    }
}

/// One row of the study.
#[derive(Clone, Debug, Serialize)]
pub struct StudyRow {
    /// Scenario.
    pub scenario: String,
    /// `3 of 5` etc.
    pub setup: String,
    /// Selected sensors.
    pub selected: Vec<u32>,
    /// Entropy after each round, bits.
    pub entropy_by_round: Vec<f64>,
    /// Final evaluation entropy, bits.
    pub entropy_bits: f64,
    /// Its standard error.
    pub std_error: f64,
    /// Accuracy.
    pub accuracy: f64,
    /// Whether every round lowered the entropy.
    pub falls_every_round: bool,
    /// Whether the gains did not increase (Prop. 1).
    pub gains_non_increasing: bool,
    /// The paper's value for this setup, where it gives one.
    pub paper_entropy_bits: Option<f64>,
}

/// IMAS² against one IPG baseline on the same final evaluation episodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedComparison {
    /// The baseline's set selector.
    pub selector: String,
    /// Its set.
    pub set: Vec<u32>,
    /// IMAS² entropy minus the baseline's, mean over the episodes, bits.
    pub entropy_difference_bits: f64,
    /// Paired standard error of that difference.
    pub entropy_difference_std_error: f64,
    /// IMAS² accuracy minus the baseline's.
    pub accuracy_difference: f64,
    /// Paired standard error of that difference.
    pub accuracy_difference_std_error: f64,
}

/// `better`, `worse` or `inconclusive` for a difference where lower is better: beyond
/// [`shared::world::CLEAR_STD_ERRORS`] standard errors or not.
pub fn verdict(difference: f64, std_error: f64) -> &'static str {
    let d = Estimate { mean: difference, std_error, samples: 0 };
    if d.clearly_negative() {
        "better"
    } else if d.clearly_positive() {
        "worse"
    } else {
        "inconclusive"
    }
}

/// The whole experiment.
#[derive(Clone, Debug, Serialize)]
pub struct ExperimentReport {
    /// Budget used.
    pub budget: Budget,
    /// Seed.
    pub seed: u64,
    /// IMAS² on paper-stoch-large, 5 of 9.
    pub table1_imas2: PlanReport,
    /// The IPG baselines: the paper's three sets, then our selectors' sets.
    pub table1_baselines: Vec<BaselineReport>,
    /// IMAS² against each of them, paired on the final evaluation episodes.
    pub table1_paired: Vec<PairedComparison>,
    /// The study.
    pub study: Vec<StudyRow>,
    /// Checks of the paper's trends, in words.
    pub trends: Vec<String>,
    /// The report as markdown.
    #[serde(skip)]
    pub markdown: String,
}

/// Runs everything into `out`, every policy trained by `backend`.
pub fn paper(out: &Path, budget: Budget, backend: Backend, seed: u64, progress: &dyn Progress) -> Result<ExperimentReport> {
    let (train, eval_samples) = budget.settings();
    let train = TrainConfig { backend, ..train };
    let all: Vec<u32> = (0..9).collect();
    let stoch_large = builtin("paper-stoch-large").expect("built-in");
    let config = |candidates: Vec<u32>, k| PlanConfig { candidates, k, train, eval_samples, seed, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None };

    let imas2 = plan(&out.join("table1/imas2"), &stoch_large, &config(all.clone(), 5), true, progress)?;
    // The paper's three sets (the rows of its Table 1, in order), then our selectors' sets.
    let mut baselines = Vec::new();
    for (name, set) in PAPER_SETS {
        baselines.push(ipg(Some(&out.join(format!("table1/ipg-{name}"))), &stoch_large, &set, name, &train, eval_samples, seed, progress)?);
    }
    for selector in Selector::ALL {
        let set = select(&stoch_large, &all, 5, selector, seed)?;
        baselines.push(ipg(Some(&out.join(format!("table1/ipg-{}", selector.name()))), &stoch_large, &set, selector.name(), &train, eval_samples, seed, progress)?);
    }

    let mut study = Vec::new();
    for name in ["paper-det-small", "paper-stoch-small", "paper-det-large", "paper-stoch-large"] {
        let scenario = builtin(name).expect("built-in");
        for (n, k) in [(5u32, 3usize), (7, 4), (9, 5)] {
            let dir = out.join(format!("study/{name}-{k}of{n}"));
            let report = if name == "paper-stoch-large" && n == 9 {
                imas2.clone()
            } else {
                plan(&dir, &scenario, &config((0..n).collect(), k), true, progress)?
            };
            let by_round: Vec<f64> = report.rounds.iter().map(|r| r.entropy_bits).collect();
            let (p3, p5) = paper_study(name);
            study.push(StudyRow {
                scenario: name.into(),
                setup: format!("{k} of {n}"),
                selected: report.selected.clone(),
                falls_every_round: report.rounds.iter().all(|r| r.gain_bits > 0.0),
                gains_non_increasing: report.certificate.gains_non_increasing,
                entropy_by_round: by_round,
                entropy_bits: report.evaluation.entropy_bits,
                std_error: report.evaluation.std_error,
                accuracy: report.evaluation.accuracy,
                paper_entropy_bits: match k {
                    3 => Some(p3),
                    5 => Some(p5),
                    _ => None,
                },
            });
        }
    }

    let paired = paired_with_baselines(out, &stoch_large, &baselines, eval_samples, seed)?;
    let mut trends = trends(&study, &paired);
    // The trained policies against the strongest untrained ones of the same sensors.
    for r in imas2.comparison.iter().flat_map(|c| &c.rows).filter(|r| is_strong_untrained(r)) {
        if let (Some(d), Some(se)) = (r.minus_trained_bits, r.minus_trained_std_error) {
            trends.push(format!(
                "IMAS²'s trained policies vs the {} policy of the same sensors, paired: entropy {:+.4} ± {se:.4} bits ({})",
                r.policy,
                -d,
                verdict(-d, se)
            ));
        }
    }
    for r in imas2.comparison.iter().flat_map(|c| &c.rows).filter(|r| r.untrained() == Some(UntrainedRow::Pooled)) {
        if let (Some(d), Some(se)) = (r.minus_trained_bits, r.minus_trained_std_error) {
            trends.push(format!(
                "For scale, the same sensors sharing every observation ({}, a reference no decentralised policy can follow): {:+.4} ± {se:.4} bits, pooled − trained, paired",
                r.policy, d
            ));
        }
    }
    for r in imas2.comparison.iter().flat_map(|c| &c.rows).filter(|r| r.untrained() == Some(UntrainedRow::EveryView)) {
        if let (Some(d), Some(se)) = (r.minus_trained_bits, r.minus_trained_std_error) {
            trends.push(format!(
                "The floor under every policy of the same sensors (every-view: each sensor through all four views at once): {:+.4} ± {se:.4} bits, bound − trained, paired",
                d
            ));
        }
    }
    let markdown = markdown(budget, seed, &imas2, &baselines, &study, &trends);
    let report = ExperimentReport { budget, seed, table1_imas2: imas2, table1_baselines: baselines, table1_paired: paired, study, trends, markdown };
    write_atomically(&out.join("experiment.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomically(&out.join("experiment.md"), report.markdown.as_bytes())?;
    Ok(report)
}

/// Re-evaluates IMAS²'s and every baseline's policies on the final
/// evaluation episodes (the very episodes of their reports) and pairs them.
fn paired_with_baselines(out: &Path, scenario: &shared::scenario::Scenario, baselines: &[BaselineReport], eval_samples: usize, seed: u64) -> Result<Vec<PairedComparison>> {
    let model = shared::model::Model::new(scenario)?;
    let final_seed = derive_seed(seed, SeedPurpose::Final, 0);
    let (plan, _, imas2) = load_plan(&out.join("table1/imas2"))?;
    let ours = plan_outcomes(&model, &imas2, plan.objective, eval_samples, final_seed)?;
    let correct = |o: &[Outcome]| o.iter().map(|x| (x.true_type == x.map_type) as u8 as f64).collect::<Vec<f64>>();
    baselines
        .iter()
        .map(|b| {
            let dir = RunDir::new(out.join(format!("table1/ipg-{}", b.selector)));
            let policies: Vec<(u32, Lstm)> = b.set.iter().map(|&id| Ok((id, weights::from_bytes(&dir.read_recorded(&dir.policy(id), "written by imas2 baseline ipg")?)?.0))).collect::<Result<_>>()?;
            let theirs = plan_outcomes(&model, &policies, plan.objective, eval_samples, final_seed)?;
            let h = Estimate::paired_difference(&Outcome::entropies(&ours), &Outcome::entropies(&theirs));
            let a = Estimate::paired_difference(&correct(&ours), &correct(&theirs));
            Ok(PairedComparison {
                selector: b.selector.clone(),
                set: b.set.clone(),
                entropy_difference_bits: h.mean,
                entropy_difference_std_error: h.std_error,
                accuracy_difference: a.mean,
                accuracy_difference_std_error: a.std_error,
            })
        })
        .collect()
}

fn trends(study: &[StudyRow], paired: &[PairedComparison]) -> Vec<String> {
    let mut t = Vec::new();
    let yes = |b: bool| if b { "holds" } else { "DOES NOT HOLD" };
    let in_runs = |n: usize| if n == study.len() { format!("holds in all {n} runs") } else { format!("holds in {n} of {} runs", study.len()) };
    let falls = study.iter().filter(|r| r.falls_every_round).count();
    t.push(format!("entropy falls every round: {}", in_runs(falls)));
    let dim = study.iter().filter(|r| r.gains_non_increasing).count();
    t.push(format!("gains diminish every round (Prop. 1, point estimates): {}", in_runs(dim)));
    let get = |s: &str, setup: &str| study.iter().find(|r| r.scenario == s && r.setup == setup).map(|r| r.entropy_bits).unwrap_or(f64::NAN);
    let setups = ["3 of 5", "4 of 7", "5 of 9"];
    let large_lt_small = setups.iter().all(|s| get("paper-det-large", s) < get("paper-det-small", s) && get("paper-stoch-large", s) < get("paper-stoch-small", s));
    t.push(format!("large range < small range: {}", yes(large_lt_small)));
    let det_lt_stoch = setups.iter().all(|s| get("paper-det-small", s) < get("paper-stoch-small", s) && get("paper-det-large", s) < get("paper-stoch-large", s));
    t.push(format!("deterministic < stochastic: {}", yes(det_lt_stoch)));
    for p in paired {
        t.push(format!(
            "IMAS² vs IPG on the {} set {:?}, paired on the same episodes: entropy {:+.4} ± {:.4} bits ({}), accuracy {:+.1} ± {:.1} points ({})",
            p.selector,
            p.set,
            p.entropy_difference_bits,
            p.entropy_difference_std_error,
            verdict(p.entropy_difference_bits, p.entropy_difference_std_error),
            100.0 * p.accuracy_difference,
            100.0 * p.accuracy_difference_std_error,
            // Higher accuracy is better: the verdict of the negated difference.
            verdict(-p.accuracy_difference, p.accuracy_difference_std_error)
        ));
    }
    t
}

fn markdown(budget: Budget, seed: u64, imas2: &PlanReport, baselines: &[BaselineReport], study: &[StudyRow], trends: &[String]) -> String {
    let (train, eval) = budget.settings();
    let mut m = String::new();
    let _ = writeln!(m, "# IMAS² on the reconstructed paper scenarios\n");
    let _ = writeln!(
        m,
        "Budget `{budget:?}`: N = {} iterations, M = {} episodes, lr = {}, hidden {}, {eval} evaluation episodes, seed {seed}. \
Our scenarios reconstruct a lost layout (docs/paper-reconstruction.md): compare trends, not digits. \
Times are ours on this machine (milliseconds), the paper's on an i7-12700 (seconds).\n",
        train.iterations, train.samples, train.learning_rate, train.hidden
    );
    let _ = writeln!(m, "## Table 1: paper-stoch-large, 5 of 9\n");
    let _ = writeln!(m, "| method | set | H(Z\\|Y) bits | accuracy | ms / iteration | policy-gradient iterations | training compute (s) | paper: H | paper: accuracy | paper: s / iteration |");
    let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|");
    let e = &imas2.evaluation;
    let p = PAPER_TABLE1[0];
    let candidates: usize = imas2.rounds.iter().map(|r| r.candidates.len()).sum();
    let compute = imas2.training_seconds();
    let _ = writeln!(
        m,
        "| IMAS² | {:?} | {:.3} ± {:.3} | {:.1} % | {:.2} | {} ({candidates} trainings) | {compute:.1} | {} | {:.1} % | {} |",
        imas2.selected, e.entropy_bits, e.std_error, 100.0 * e.accuracy, imas2.ms_per_iteration, imas2.policy_gradient_iterations(), p.1, 100.0 * p.2, p.3
    );
    // The same sensors without training, on the same episodes (the plan's comparison).
    for row in imas2.comparison.iter().flat_map(|c| c.rows.iter().filter(|r| is_strong_untrained(r) || matches!(r.untrained(), Some(UntrainedRow::Pooled | UntrainedRow::EveryView))).map(move |r| (c, r))) {
        let (c, r) = row;
        let what = match r.untrained() {
            Some(UntrainedRow::BestStatic) => format!("IMAS²'s sensors, best static views [{}]", c.assignment.join(", ")),
            Some(UntrainedRow::Pooled) => format!("IMAS²'s sensors sharing every observation ({}; a reference, not decentralised)", r.policy),
            Some(UntrainedRow::EveryView) => "IMAS²'s sensors, each through all four views at once (a bound no policy of them goes below)".to_string(),
            _ => format!("IMAS²'s sensors, {} policy", r.policy),
        };
        let _ = writeln!(m, "| {what} | {:?} | {:.3} ± {:.3} | {:.1} % | — | 0 (no training) | — | — | — | — |", c.sensors, r.score.entropy_bits, r.score.std_error, 100.0 * r.score.accuracy);
    }
    // The paper's numbers belong to its own sets, the first rows; our selectors' sets have none.
    for (i, b) in baselines.iter().enumerate() {
        let e = &b.evaluation;
        let paper = PAPER_TABLE1.get(i + 1).map(|p| format!("{} | {:.1} % | {}", p.1, 100.0 * p.2, p.3)).unwrap_or_else(|| "— | — | —".into());
        let _ = writeln!(
            m,
            "| IPG, {} set | {:?} | {:.3} ± {:.3} | {:.1} % | {:.2} | {} (one joint training) | {:.1} | {paper} |",
            b.selector, b.set, e.entropy_bits, e.std_error, 100.0 * e.accuracy, b.ms_per_iteration, train.iterations, b.ms_per_iteration * train.iterations as f64 / 1e3
        );
    }
    let _ = writeln!(
        m,
        "\nIMAS²'s time per iteration is one candidate's training iteration, IPG's one iteration of all five policies together: \
compare the training compute (median time per iteration × iterations, summed over trainings), not the per-iteration times. \
The `fixed`, `paper-random` and `paper-visibility` sets are the paper's; `random` and `visibility` are our selectors' choices. \
Times measured while other trainings ran in parallel on the same cores.\n"
    );
    let _ = writeln!(m, "## Entropy vs number of sensors\n");
    let _ = writeln!(m, "| scenario | setup | selected | H after each round (bits) | final H(Z\\|Y) | accuracy | paper |");
    let _ = writeln!(m, "|---|---|---|---|---|---|---|");
    for r in study {
        let rounds: Vec<String> = r.entropy_by_round.iter().map(|h| format!("{h:.3}")).collect();
        let _ = writeln!(
            m,
            "| {} | {} | {:?} | {} | {:.3} ± {:.3} | {:.1} % | {} |",
            r.scenario,
            r.setup,
            r.selected,
            rounds.join(" → "),
            r.entropy_bits,
            r.std_error,
            100.0 * r.accuracy,
            r.paper_entropy_bits.map(|p| format!("{p}")).unwrap_or_else(|| "—".into())
        );
    }
    let _ = writeln!(m, "\n## The paper's trends on our reconstruction\n");
    for t in trends {
        let _ = writeln!(m, "- {t}");
    }
    m
}


/// The untrained rows of a plan's comparison that its trained policies are measured against: the best
/// static assignment and the two adaptive heuristics (the pooled reference, [`crate::policy::pooled`],
/// is listed for scale and never a verdict's baseline).
fn is_strong_untrained(row: &Row) -> bool {
    matches!(row.untrained(), Some(UntrainedRow::BestStatic | UntrainedRow::Myopic | UntrainedRow::Lookahead))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_need_two_standard_errors() {
        // The reviewer's example: a difference inside its standard error is no verdict.
        assert_eq!(verdict(-0.0125, 0.0127), "inconclusive");
        assert_eq!(verdict(-0.03, 0.01), "better");
        assert_eq!(verdict(0.03, 0.01), "worse");
        assert_eq!(verdict(0.0, 0.0), "inconclusive");
    }
}
