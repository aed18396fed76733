//! `imas2 run`: the whole pipeline — plan, distil, multi-process simulation,
//! report — each stage skipped when its output is already in the run directory.

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use planner::selection::baseline::Selector;
use planner::experiment::Budget;
use planner::selection::config::{PlanConfig, Schedule};
use planner::scenarios::parse_sensor_ids;
use planner::training::config::{TrainConfig, Training};
use shared::run::RunDir;
use shared::world::Objective;

use crate::args::{choice, BackendArgs, SelectionArgs, ShortlistArg};
use crate::progress::reporter;

#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    selection: SelectionArgs,
    /// `quick` (the policy gradient after a short imitation, M = 50; seconds) or `paper` (M = 100,
    /// trained as `imas2 plan --training auto`).
    #[arg(long, value_parser = choice::<Budget>(), default_value = "quick", help_heading = "Training")]
    budget: Budget,
    /// What to infer: the type (H(Z|Y)) or the whole trajectory (H(X_e|Y)) [default: type; in a
    /// directory that holds a plan, the plan's].
    #[arg(long, value_parser = choice::<Objective>(), help_heading = "Training")]
    objective: Option<Objective>,
    #[command(flatten)]
    backend: BackendArgs,
    /// How each greedy round trains its candidates. Unlike `imas2 plan` (the paper's `full`), `halving`:
    /// measured level with `full` at a quarter of the iterations (docs/results/schedules.md).
    #[arg(long, value_parser = choice::<Schedule>(), default_value = planner::experiment::BEST_SCHEDULE.name(), help_heading = "Schedule")]
    schedule: Schedule,
    /// Lazy skipping in the halving race, with this margin in bits (as `imas2 plan --lazy`).
    #[arg(long, value_name = "MARGIN", allow_negative_numbers = true, help_heading = "Schedule")]
    lazy: Option<f64>,
    /// Train only the K best-screened candidates of each round, or `all` (as `imas2 plan --shortlist`).
    #[arg(long, value_name = "K|all", value_parser = ShortlistArg::parse, help_heading = "Schedule")]
    shortlist: Option<ShortlistArg>,
    /// Passes of refinement after the greedy rounds [default: as `imas2 plan` under the paper budget,
    /// 0 under the quick one].
    #[arg(long, help_heading = "Selection")]
    refine: Option<usize>,
    /// Also train IPG baselines on the random and visibility sets (and --baseline-set).
    #[arg(long, help_heading = "Evaluation")]
    baselines: bool,
    /// A fixed set for the IPG baseline, e.g. `1,3,5,6,7` (implies --baselines).
    #[arg(long, help_heading = "Evaluation")]
    baseline_set: Option<String>,
    /// Simulated episodes, 1 to 100000000.
    #[arg(long, default_value_t = 1000, value_parser = crate::args::count(1..=crate::args::MAX_EPISODES), help_heading = "Evaluation")]
    episodes: usize,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0, help_heading = "Output")]
    seed: u64,
    /// The site's ROS map (map.yaml) the scenario was imported from, drawn under the grid in the report.
    #[arg(long, help_heading = "Output")]
    map: Option<std::path::PathBuf>,
    /// No progress bars.
    #[arg(long, help_heading = "Output")]
    quiet: bool,
}

/// A simulation this directory holds is whole: `simulation.json` and `episodes.jsonl` as `run` recorded
/// them, one log line per episode the summary counts.
fn check_simulation(dir: &RunDir) -> Result<()> {
    let summary = dir.read_simulation()?;
    let log = dir.episodes_jsonl();
    let text = String::from_utf8(dir.read_recorded(&log, "written by imas2 run")?).with_context(|| format!("{}", log.display()))?;
    let lines = text.lines().count();
    if lines != summary.episodes {
        bail!("{}: {lines} episodes, but {} counts {}; remove both to simulate again", log.display(), dir.simulation_json().display(), summary.episodes);
    }
    Ok(())
}

/// Runs `imas2 run`.
pub fn run(a: &RunArgs) -> Result<ExitCode> {
    let (scenario, candidates) = a.selection.resolve()?;
    let dir = RunDir::new(&a.selection.out);
    let model = shared::model::Model::new(&scenario)?;
    let (config, eval_samples) = plan_config(a, &model, candidates, &dir)?;
    let progress = reporter(a.quiet);
    // Checked before the work: a map that is not the scenario's is refused at once, and the simulator is
    // looked for before any stage runs, not after planning and distilling.
    let site_picture = a.map.as_deref().map(|m| site_import::grid_picture(m, &scenario.grid)).transpose()?;
    let sim_host = std::env::current_exe()?.with_file_name("sim-host");
    // sim-host starts the sensor-node executable beside it, one process per controller.
    let sensor_node = sim_host.with_file_name("sensor-node");
    if !dir.simulation_json().exists() {
        for exe in [&sim_host, &sensor_node] {
            if !exe.exists() {
                bail!("{} not found: build it beside imas2 with `cargo build --release -p sim-host`", exe.display());
            }
        }
    }
    crate::commands::plan::check_plan_memory(&scenario, &config)?;
    let plan = planner::selection::plan::plan_on(&planner::execution::Local, dir.root(), &scenario, &model, &config, true, progress.as_ref())?;
    if let Some(png) = site_picture {
        let _lock = dir.lock()?;
        shared::run::write_atomically(&dir.site_png(), &png)?;
        dir.record(&[dir.site_png()])?;
    }
    let fidelity = distil(a, &dir, eval_samples, progress.as_ref())?;
    if !dir.deployment_yaml().exists() {
        let _lock = dir.lock()?;
        shared::run::write_atomically(&dir.deployment_yaml(), planner::deployment::placement::deployment_yaml(&scenario, &planner::deployment::placement::placements(&scenario, &plan.selected)?).as_bytes())?;
        dir.record(&[dir.deployment_yaml()])?;
    }
    simulate(a, &dir, &sim_host)?;
    if a.baselines || a.baseline_set.is_some() {
        train_baselines(a, &dir, &scenario, &config, eval_samples, progress.as_ref())?;
    }
    eprintln!("[4/4] report");
    let index = crate::report::write_report(dir.root())?;
    print_summary(&dir, &plan, &fidelity, &index)
}

/// The plan `run` makes (or resumes) with its budget, and the evaluation episodes of that budget; says so
/// on standard error.
fn plan_config(a: &RunArgs, model: &shared::model::Model, candidates: Vec<u32>, dir: &RunDir) -> Result<(PlanConfig, usize)> {
    let k = a.selection.k;
    // `run` always resumes what its directory holds.
    let recorded = planner::selection::plan::recorded_config(dir.root())?;
    let objective = a.objective.or(recorded.as_ref().map(|c| c.train.objective)).unwrap_or(Objective::Type);
    let (train, eval_samples) = a.budget.best_settings(model.state_count(), objective);
    let train = TrainConfig { backend: a.backend.backend()?, objective, ..train };
    let defaults = Training::Auto.defaults(model.state_count(), objective);
    let default_refine = match a.budget {
        Budget::Quick => 0,
        Budget::Paper => defaults.refine,
    };
    let refine = a.refine.or(recorded.as_ref().map(|c| c.refine)).unwrap_or(default_refine);
    let shortlist = ShortlistArg::resolve(a.shortlist, recorded.as_ref(), defaults.shortlist);
    eprintln!(
        "[1/4] plan: IMAS², {k} of {:?}, {} budget ({} iterations imitating the {} policy, then {} policy-gradient iterations), {} schedule, {refine} refinement passes{}",
        candidates,
        a.budget.name(),
        train.imitate_myopic,
        train.teacher.name(),
        train.iterations,
        a.schedule.name(),
        shortlist.map(|k| format!(", the {k} best screened candidates of each round trained")).unwrap_or_default()
    );
    Ok((PlanConfig { candidates, k, train, eval_samples, seed: a.seed, refine, schedule: a.schedule, lazy_margin_bits: a.lazy, shortlist }, eval_samples))
}

/// The distillation stage, unless `fidelity.json` is there: the controllers at the size chosen by
/// default. Returns the fidelity report, warning when the size missed its goal.
fn distil(a: &RunArgs, dir: &RunDir, eval_samples: usize, progress: &dyn planner::progress::Progress) -> Result<planner::deployment::distill::FidelityReport> {
    eprintln!("[2/4] distil into finite-state controllers");
    if !dir.fidelity_json().exists() {
        let rollouts = if a.budget == Budget::Quick { 1000 } else { 2000 };
        let goal = planner::deployment::distill::SizeGoal { max_delta_bits: planner::deployment::distill::DEFAULT_MAX_DELTA_BITS, max_blob_bytes: planner::deployment::distill::DEFAULT_MAX_BLOB_BYTES, rollouts, seed: a.seed };
        planner::deployment::distill::distill_plan_sized(dir.root(), &goal, 2 * eval_samples, a.seed, progress)?;
    }
    let fidelity: planner::deployment::distill::FidelityReport = dir.read_recorded_json(&dir.fidelity_json(), "written by imas2 distill")?;
    if let Some(c) = fidelity.size_choice.as_ref().filter(|c| !c.met) {
        eprintln!("warning: the distilled controllers miss their goal: {}", c.verdict);
    }
    Ok(fidelity)
}

/// The simulation stage: the `sim-host` binary `exe` on the plan's controllers, unless the directory
/// holds a whole simulation already.
fn simulate(a: &RunArgs, dir: &RunDir, exe: &std::path::Path) -> Result<()> {
    eprintln!("[3/4] simulate: one sensor-node process per controller, {} episodes", a.episodes);
    if dir.simulation_json().exists() {
        return check_simulation(dir);
    }
    let _lock = dir.lock()?;
    let out = std::process::Command::new(exe)
        .args(["--plan".as_ref(), dir.root().as_os_str(), "--episodes".as_ref(), a.episodes.to_string().as_ref(), "--seed".as_ref(), a.seed.to_string().as_ref(), "--json".as_ref(), "--log".as_ref(), dir.episodes_jsonl().as_os_str()])
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("running {}", exe.display()))?;
    if !out.status.success() {
        bail!("sim-host failed ({})", out.status);
    }
    shared::run::write_atomically(&dir.simulation_json(), &out.stdout)?;
    dir.record(&[dir.simulation_json(), dir.episodes_jsonl()])?;
    check_simulation(dir)
}

/// IPG baselines on `--baseline-set` and each selector's set, with the plan's budget, each unless the
/// directory holds it.
fn train_baselines(a: &RunArgs, dir: &RunDir, scenario: &shared::scenario::Scenario, config: &PlanConfig, eval_samples: usize, progress: &dyn planner::progress::Progress) -> Result<()> {
    eprintln!("[+] IPG baselines on the same budgets and evaluation episodes");
    let mut sets = Vec::new();
    if let Some(spec) = &a.baseline_set {
        sets.push(("fixed", parse_sensor_ids(spec, scenario)?));
    }
    for selector in Selector::ALL {
        sets.push((selector.name(), planner::selection::baseline::select(scenario, &config.candidates, config.k, selector, a.seed)?));
    }
    for (name, set) in sets {
        let out = dir.baseline(name);
        if !out.baseline_json().exists() {
            planner::selection::baseline::ipg(Some(out.root()), scenario, &set, name, &config.train, eval_samples, a.seed, progress)?;
        }
    }
    Ok(())
}

/// What the run found, on standard output.
fn print_summary(dir: &RunDir, plan: &planner::selection::report::PlanReport, fidelity: &planner::deployment::distill::FidelityReport, index: &std::path::Path) -> Result<ExitCode> {
    let sim = dir.read_simulation()?;
    let what = plan.objective.label();
    outln!("scenario {}: selected {:?}", plan.scenario, plan.selected);
    outln!(
        "  planner: {what} = {:.4} ± {:.4} bits, accuracy {:.1} % ({} episodes)",
        plan.evaluation.entropy_bits, plan.evaluation.std_error, 100.0 * plan.evaluation.accuracy, plan.evaluation.samples
    );
    outln!(
        "  simulation ({} episodes, {} faults): {what} = {:.4} ± {:.4} bits, accuracy {:.1} %, step p50 {:.0} µs",
        sim.episodes,
        sim.faults.len(),
        sim.entropy_bits,
        sim.std_error,
        100.0 * sim.accuracy,
        sim.latency.p50_us
    );
    outln!("  controllers: ΔH = {:+.4} ± {:.4} bits against the trained LSTMs{}", fidelity.delta_entropy_bits, fidelity.delta_std_error, fidelity.size_choice.as_ref().map(|c| format!("; {}", c.verdict)).unwrap_or_default());
    if fidelity.sensors.len() > 1 {
        let each: Vec<String> = fidelity
            .sensors
            .iter()
            .filter_map(|s| s.delta_beside_trained.map(|d| format!("sensor {} {:+.4} ± {:.4}{}", s.sensor, d.mean, d.std_error, s.held_view.as_ref().map_or_else(String::new, |h| format!(" (plays {})", h.policy_words())))))
            .collect();
        outln!("  each blob beside the others' LSTMs: {}", each.join(", "));
    }
    outln!("  certificate: {}", plan.certificate.statement);
    outln!("  deployment: {}", dir.deployment_yaml().display());
    outln!("  report: {}", index.display());
    Ok(ExitCode::SUCCESS)
}
