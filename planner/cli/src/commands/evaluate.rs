//! `imas2 evaluate`: the Monte-Carlo (and, on tiny scenarios, exact) value
//! of a sensor set under simple policies, or of a plan's controllers.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use planner::policy::bound::EVERY_VIEW;
use planner::policy::named::PolicySpec;
use planner::policy::pooled::PooledPolicy;
use planner::policy::SensingPolicy;
use planner::scenarios::{load, parse_sensor_ids};
use planner::policy::team::Participant;
use planner::training::config::Backend;
use serde::Serialize;
use shared::model::Model;
use shared::world::{Evaluation, Objective};

use crate::args::{plan_objective, CommonEval};

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Controllers {
    /// The trained LSTM policies.
    Lstm,
    /// The distilled blobs, run by the runtime crate.
    Fsc,
    /// The trained LSTM policies, stepped one episode at a time through libtorch (feature `torch`): a check of `lstm`.
    LstmTorch,
}

#[derive(Args)]
pub struct EvaluateArgs {
    #[command(flatten)]
    pub common: CommonEval,
    /// Sensor ids: `none`, `all`, `0,3,5`, `0-4`.
    #[arg(long, conflicts_with = "plan")]
    pub sensors: Option<String>,
    /// `uniform`, `cycle`, `fixed:NW|NE|SW|SE`, `myopic` (one-step information gain on the sensor's own
    /// history), `lookahead` (two-step information gain; about 12 ms per sensor and episode at a 100×100 site), `lookahead:N` (N steps
    /// ahead, 2 to 4; each step more costs about 15 times at paper size) or `optimal` (the
    /// sensor's Bayes-optimal policy alone; tiny scenarios); one for all sensors, or a comma list, one per
    /// sensor. Or, for the whole set, `pooled:myopic`, `pooled:lookahead` or `pooled:lookahead:N`: every
    /// sensor runs that policy on the belief of all the set's observations (a reference of sensors that
    /// share their records, which no decentralised policy is expected to reach). Or `every-view`: a
    /// bound, not a policy: each sensor sees through all four of its views every step, each drawn on
    /// its own; no policy of the same sensors, coordinated or not, has a lower expected entropy. The
    /// information-gain policies are the --objective's: for the trajectory objective a view's gain is
    /// its observation's information about the robot's state.
    #[arg(long, default_value = "uniform", conflicts_with = "plan")]
    pub policy: String,
    /// Evaluate the trained policies of this plan directory instead (its scenario and selected sensors).
    #[arg(long, conflicts_with = "scenario")]
    pub plan: Option<PathBuf>,
    /// With --plan: the LSTM policies, or the distilled blobs run by the runtime.
    #[arg(long, value_enum, default_value_t = Controllers::Lstm, requires = "plan")]
    pub controllers: Controllers,
    /// Also enumerate every observation sequence for the exact value (tiny scenarios only).
    #[arg(long)]
    pub exact: bool,
    /// With --plan: also evaluate the LSTM policies of this other plan of the same scenario and
    /// objective on the same episodes, and report the paired difference (--plan's minus this one's).
    #[arg(long, requires = "plan")]
    pub against: Option<PathBuf>,
    /// With --plan: score the plan (and --against's) on --objective even where the plan infers another.
    #[arg(long, requires_all = ["plan", "objective"])]
    pub objective_override: bool,
    /// With --sensors: also evaluate the same sensors under these policies (as --policy takes them) on
    /// the same episodes, and report the paired difference (--policy's minus these).
    #[arg(long, conflicts_with = "plan", requires = "sensors")]
    pub against_policy: Option<String>,
}

#[derive(Serialize)]
struct EvaluateReport<'a> {
    scenario: &'a str,
    scenario_fingerprint: String,
    sensors: &'a [u32],
    policies: Vec<String>,
    seed: u64,
    #[serde(flatten)]
    evaluation: &'a Evaluation,
    #[serde(skip_serializing_if = "Option::is_none")]
    exact: Option<ExactReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    against: Option<AgainstReport>,
}

/// `--against` or `--against-policy`: the other plan, or the same sensors under other policies, on the
/// same episodes.
#[derive(Serialize)]
struct AgainstReport {
    #[serde(skip_serializing_if = "Option::is_none")]
    plan: Option<String>,
    /// Per sensor, the policy `--against-policy` names.
    #[serde(skip_serializing_if = "Option::is_none")]
    policies: Option<Vec<String>>,
    sensors: Vec<u32>,
    entropy_bits: f64,
    std_error: f64,
    /// `--plan`'s entropy minus the other's, per episode, averaged.
    difference_bits: f64,
    difference_std_error: f64,
}

impl AgainstReport {
    /// The other evaluation (`theirs`, of `sensors`) beside `mine`, the same episodes in the same order:
    /// its value and the paired difference.
    fn of(model: &Model, objective: shared::world::Objective, mine: &[shared::world::Outcome], theirs: &[shared::world::Outcome], plan: Option<String>, policies: Option<Vec<String>>, sensors: Vec<u32>) -> Self {
        let difference = shared::world::Estimate::paired_difference(&shared::world::Outcome::entropies(mine), &shared::world::Outcome::entropies(theirs));
        let other = Evaluation::from_outcomes(model, objective, theirs);
        AgainstReport { plan, policies, sensors, entropy_bits: other.entropy_bits, std_error: other.std_error, difference_bits: difference.mean, difference_std_error: difference.std_error }
    }
}

#[derive(Serialize)]
struct ExactReport {
    entropy_bits: f64,
    accuracy: f64,
    sequences: usize,
}

impl From<planner::evaluation::exact::Exact> for ExactReport {
    fn from(e: planner::evaluation::exact::Exact) -> Self {
        ExactReport { entropy_bits: e.entropy_bits, accuracy: e.accuracy, sequences: e.leaves }
    }
}

/// Filter steps `--exact` may try before it refuses (a few seconds of work).
const EXACT_MAX_STEPS: usize = 5_000_000;

/// Refuses an evaluation whose episodes would not fit in the machine's memory: per episode and run its
/// outcome and, while it is scored, its robot path and every sensor's actions and observations.
fn check_evaluation_memory(scenario: &shared::scenario::Scenario, sensors: usize, samples: usize, runs: usize) -> Result<()> {
    let episode = 24.0 + scenario.horizon as f64 * (4.0 + 3.0 * sensors as f64);
    crate::args::check_memory(&format!("--samples {samples}"), 2.0 * runs as f64 * samples as f64 * episode)
}

/// Runs `imas2 evaluate`.
pub fn run(a: &EvaluateArgs) -> Result<ExitCode> {
    let c = &a.common;
    if c.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if let Some(dir) = &a.plan {
        let (plan, scenario, policies) = planner::selection::plan::load_plan(dir)?;
        check_evaluation_memory(&scenario, plan.selected.len(), c.samples, if a.against.is_some() { 2 } else { 1 })?;
        let objective = plan_objective(c.objective, a.objective_override, plan.objective, dir)?;
        if a.exact && a.controllers != Controllers::Lstm {
            bail!("--exact with --plan enumerates the plan's LSTM policies only (--controllers lstm, the default)");
        }
        if a.against.is_some() && a.controllers != Controllers::Lstm {
            bail!("--against compares the two plans' LSTM policies only (--controllers lstm, the default)");
        }
        let started = Instant::now();
        let mut against = None;
        let evaluation = match a.controllers {
            Controllers::Lstm if a.against.is_some() => {
                let other_dir = a.against.as_ref().expect("checked");
                let (other, _, other_policies) = planner::selection::plan::load_plan(other_dir).with_context(|| format!("--against {}", other_dir.display()))?;
                if other.scenario_fingerprint != plan.scenario_fingerprint {
                    bail!("--against {}: its scenario (fingerprint {}) is not --plan's ({})", other_dir.display(), other.scenario_fingerprint, plan.scenario_fingerprint);
                }
                if other.objective != plan.objective {
                    bail!("--against {}: it infers {}, --plan infers {}", other_dir.display(), other.objective.label(), plan.objective.label());
                }
                let model = Model::new(&scenario)?;
                let mine = planner::selection::plan::plan_outcomes(&model, &policies, objective, c.samples, c.seed)?;
                let theirs = planner::selection::plan::plan_outcomes(&model, &other_policies, objective, c.samples, c.seed)?;
                against = Some(AgainstReport::of(&model, objective, &mine, &theirs, Some(other_dir.display().to_string()), None, other.selected.clone()));
                Evaluation::from_outcomes(&model, objective, &mine)
            }
            Controllers::Lstm => planner::selection::plan::evaluate_plan(&scenario, &policies, objective, c.samples, c.seed)?,
            Controllers::Fsc => {
                let model = Model::new(&scenario)?;
                let blobs = planner::deployment::controllers::load_blobs(dir, &model, &plan.selected)?;
                planner::deployment::controllers::evaluate_controllers(&model, &blobs, objective, c.samples, c.seed)?
            }
            Controllers::LstmTorch => evaluate_on_torch(&scenario, &policies, objective, c.samples, c.seed)?,
        };
        let elapsed = started.elapsed();
        let ids = plan.selected.clone();
        let kind = match a.controllers {
            Controllers::Lstm => "lstm",
            Controllers::Fsc => "fsc",
            Controllers::LstmTorch => "lstm-torch",
        };
        let exact = if a.exact {
            let model = Model::new(&scenario)?;
            let frozen: Vec<(usize, planner::training::lstm::FrozenLstm)> = policies.iter().map(|(id, l)| (model.sensor_index(*id).expect("load_plan checked the sensors"), planner::training::lstm::FrozenLstm::new(l.clone()))).collect();
            let participants: Vec<Participant<'_>> = frozen.iter().map(|(sensor, p)| Participant { sensor: *sensor, policy: p }).collect();
            let e = planner::evaluation::exact::exact(&model, &participants, objective, EXACT_MAX_STEPS)?;
            Some(e.into())
        } else {
            None
        };
        let report = EvaluateReport {
            scenario: &scenario.name,
            scenario_fingerprint: plan.scenario_fingerprint.clone(),
            sensors: &ids,
            policies: ids.iter().map(|_| kind.to_string()).collect(),
            seed: c.seed,
            evaluation: &evaluation,
            exact,
            against,
        };
        return print_evaluation(&report, c, elapsed);
    }
    let scenario = load(c.scenario.as_deref().context("--scenario (or --plan) is required")?)?;
    let model = Model::new(&scenario)?;
    let ids = parse_sensor_ids(a.sensors.as_deref().context("--sensors is required with --scenario (`none` for no sensor)")?, &scenario)?;
    check_evaluation_memory(&scenario, ids.len(), c.samples, if a.against_policy.is_some() { 2 } else { 1 })?;
    let started = Instant::now();
    let objective = c.chosen_objective();
    let (names, outcomes, exact) = policy_outcomes(&model, &ids, &a.policy, "--policy", c, objective, a.exact)?;
    let evaluation = Evaluation::from_outcomes(&model, objective, &outcomes);
    let against = match &a.against_policy {
        Some(spec) => {
            let (policies, theirs, _) = policy_outcomes(&model, &ids, spec, "--against-policy", c, objective, false)?;
            Some(AgainstReport::of(&model, objective, &outcomes, &theirs, None, Some(policies), ids.clone()))
        }
        None => None,
    };
    let report = EvaluateReport {
        scenario: &scenario.name,
        scenario_fingerprint: format!("{:016x}", scenario.fingerprint()),
        sensors: &ids,
        policies: names,
        seed: c.seed,
        evaluation: &evaluation,
        exact,
        against,
    };
    print_evaluation(&report, c, started.elapsed())
}

/// The model positions of `ids` (checked ids) for a policy or bound of the whole set, named by `what`
/// in the error when the set is empty.
fn whole_set(model: &Model, ids: &[u32], what: &str) -> Result<Vec<usize>> {
    if ids.is_empty() {
        bail!("{what}: give at least one sensor");
    }
    Ok(ids.iter().map(|&id| model.sensor_index(id).expect("checked ids")).collect())
}

/// The episodes of sensors `ids` under `policy` (the text of `option`: one spec for all, one per
/// sensor, a pooled policy for the whole set, or the every-view bound), scored on `objective`: each
/// sensor's policy name, the outcomes and, with `exact`, the exact value.
fn policy_outcomes(model: &Model, ids: &[u32], policy: &str, option: &str, c: &CommonEval, objective: Objective, exact: bool) -> Result<(Vec<String>, Vec<shared::world::Outcome>, Option<ExactReport>)> {
    if policy.trim().starts_with(PooledPolicy::PREFIX) {
        let pooled: PooledPolicy = policy.trim().parse().map_err(|e| anyhow::anyhow!("{option}: {e}"))?;
        let sensors = whole_set(model, ids, &format!("{option} {pooled}"))?;
        if exact {
            bail!("--exact enumerates per-sensor policies only, not {option} {pooled}");
        }
        let outcomes = planner::policy::pooled::pooled_outcomes(model, &sensors, pooled, objective, c.samples, c.seed, crate::progress::reporter(false).as_ref())?;
        return Ok((ids.iter().map(|_| pooled.to_string()).collect(), outcomes, None));
    }
    if policy.trim() == EVERY_VIEW {
        let sensors = whole_set(model, ids, &format!("{option} {EVERY_VIEW}"))?;
        let outcomes = planner::policy::bound::every_view_outcomes(model, &sensors, objective, c.samples, c.seed, crate::progress::reporter(false).as_ref())?;
        let exact = if exact {
            let e = planner::policy::bound::every_view_exact(model, &sensors, objective, EXACT_MAX_STEPS)?;
            Some(e.into())
        } else {
            None
        };
        return Ok((ids.iter().map(|_| EVERY_VIEW.to_string()).collect(), outcomes, exact));
    }
    let specs: Vec<&str> = policy.split(',').map(str::trim).collect();
    if specs.iter().any(|s| s.starts_with(PooledPolicy::PREFIX)) {
        bail!("{option}: a pooled policy is the whole set's (every sensor on everyone's observations); give it alone, not in a list");
    }
    if specs.contains(&EVERY_VIEW) {
        bail!("{option}: {EVERY_VIEW} is a bound for the whole set (every sensor through all its views); give it alone, not in a list");
    }
    if specs.len() != 1 && specs.len() != ids.len() {
        bail!("{option}: {} policies given for {} sensors (give one, or one per sensor)", specs.len(), ids.len());
    }
    let policies: Vec<Box<dyn SensingPolicy + '_>> = ids
        .iter()
        .enumerate()
        .map(|(i, &id)| {
            let spec: PolicySpec = specs[if specs.len() == 1 { 0 } else { i }].parse().map_err(|e| anyhow::anyhow!("{option}: {e}"))?;
            spec.build(model, model.sensor_index(id).expect("checked ids"), objective).with_context(|| format!("{option} {spec} for sensor {id}"))
        })
        .collect::<Result<_>>()?;
    let participants: Vec<Participant<'_>> = ids
        .iter()
        .zip(&policies)
        .map(|(&id, p)| Participant { sensor: model.sensor_index(id).expect("checked ids"), policy: p.as_ref() })
        .collect();
    // A bar on stderr when it is a terminal (indicatif draws nothing otherwise): long evaluations show their ETA.
    let outcomes = planner::evaluation::outcomes_reporting(model, &participants, objective, c.samples, c.seed, "", crate::progress::reporter(false).as_ref())?;
    let exact = if exact {
        let e = planner::evaluation::exact::exact(model, &participants, objective, EXACT_MAX_STEPS)?;
        Some(e.into())
    } else {
        None
    };
    Ok((policies.iter().map(|p| p.describe()).collect(), outcomes, exact))
}

/// The plan's LSTMs stepped through libtorch, where this build has it.
fn evaluate_on_torch(scenario: &shared::scenario::Scenario, policies: &[(u32, planner::training::lstm::Lstm)], objective: Objective, samples: usize, seed: u64) -> Result<shared::world::Evaluation> {
    Backend::TorchCpu.check().map_err(anyhow::Error::msg)?;
    #[cfg(feature = "torch")]
    return planner::training::torch_lstm::evaluate_plan(scenario, policies, objective, samples, seed);
    #[cfg(not(feature = "torch"))]
    {
        let _ = (scenario, policies, objective, samples, seed);
        unreachable!("Backend::check refuses torch backends without the feature")
    }
}

fn print_evaluation(report: &EvaluateReport<'_>, c: &CommonEval, elapsed: std::time::Duration) -> Result<ExitCode> {
    let evaluation = report.evaluation;
    let ids = report.sensors;
    let mut out = std::io::stdout().lock();
    if c.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?).map_err(crate::stdout_error)?;
        return Ok(ExitCode::SUCCESS);
    }
    let what = report.evaluation.objective.label();
    let sensors = if ids.is_empty() { "none".to_string() } else { ids.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",") };
    writeln!(out, "scenario {}, sensors {sensors} ({}), {} episodes, seed {}", report.scenario, report.policies.join(","), c.samples, c.seed).map_err(crate::stdout_error)?;
    writeln!(out, "{what} = {:.4} ± {:.4} bits", evaluation.entropy_bits, evaluation.std_error).map_err(crate::stdout_error)?;
    writeln!(out, "MAP accuracy = {:.1} % ± {:.1}", 100.0 * evaluation.accuracy, 100.0 * evaluation.accuracy_std_error).map_err(crate::stdout_error)?;
    if let Some(e) = &report.exact {
        writeln!(out, "exact: {what} = {:.6} bits, accuracy {:.4} ({} observation sequences)", e.entropy_bits, e.accuracy, e.sequences).map_err(crate::stdout_error)?;
    }
    if let Some(o) = &report.against {
        let sensors = o.sensors.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",");
        let that = match (&o.plan, &o.policies) {
            (Some(plan), _) => plan.clone(),
            (None, Some(policies)) => policies.join(","),
            (None, None) => String::new(),
        };
        writeln!(out, "against {that} (sensors {sensors}): {what} = {:.4} ± {:.4} bits; this − that = {:+.4} ± {:.4} bits (paired, the same episodes)", o.entropy_bits, o.std_error, o.difference_bits, o.difference_std_error).map_err(crate::stdout_error)?;
    }
    writeln!(out, "confusion (rows: true type, columns: MAP type)").map_err(crate::stdout_error)?;
    let width = evaluation.type_names.iter().map(|n| n.len()).max().unwrap_or(4).max(8);
    write!(out, "  {:width$}", "").map_err(crate::stdout_error)?;
    for n in &evaluation.type_names {
        write!(out, " {n:>width$}").map_err(crate::stdout_error)?;
    }
    writeln!(out).map_err(crate::stdout_error)?;
    for (n, row) in evaluation.type_names.iter().zip(&evaluation.confusion) {
        write!(out, "  {n:width$}").map_err(crate::stdout_error)?;
        for v in row {
            write!(out, " {v:>width$}").map_err(crate::stdout_error)?;
        }
        writeln!(out).map_err(crate::stdout_error)?;
    }
    eprintln!("({:.3} s, {:.0} episodes/s)", elapsed.as_secs_f64(), c.samples as f64 / elapsed.as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

