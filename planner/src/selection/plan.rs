//! IMAS² (the paper's Algorithm 1, with the argmax over `N \ K^(i−1)`):
//! greedy sensor selection with a policy trained for every candidate of
//! every round, checkpointed so that an interrupted run resumes exactly.
//!
//! Round `i` trains every remaining candidate beside the `i − 1` frozen
//! policies chosen so far (in parallel over candidates; each training is
//! single-threaded, starts from the sensor's own network — the same in every
//! round — and uses the round's training episodes, so results do not depend on
//! the thread count or the order in which candidates finish), scores each
//! trained candidate's joint objective on the same `E` evaluation episodes,
//! and keeps the lowest (ties: the lower sensor id). How much each candidate
//! trains is the [`Schedule`]'s: all `N` iterations ([`crate::selection::round`]), or a
//! halving race ([`crate::selection::halving`]) in which only the winner has all `N`.
//!
//! Output directory:
//! - `plan.json` — the selection, every round's scores and gains, the
//!   certificate check, the final evaluation; see [`PlanReport`].
//! - `scenario.toml` — the scenario the plan was made for.
//! - `policies/sensor-<id>.safetensors` — each selected policy.
//! - `training_curves.csv` — `round,sensor,iteration,entropy_bits` for every candidate.
//! - `warm_start_curves.csv` — `sensor,iteration,entropy_bits`, every candidate's warm start (the
//!   network under imitation alone on one batch, [`crate::training::warm_start::warm_start`]), when it had one.
//! - `checkpoints/warm-start/sensor-<id>.csv` — one candidate's warm-start curve, written when made.
//! - `checkpoints/round-<i>/sensor-<id>.{safetensors,json}` — one per trained
//!   candidate; the JSON is written last and marks the checkpoint complete;
//!   `checkpoints/round-<i>/cut-<j>.json` — a halving race's decisions;
//!   `checkpoints/round-<i>/skipped.json` — lazy skipping's (`--lazy`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::scenario::Scenario;
use shared::world::{Estimate, Evaluation, Objective, Outcome};
use shared::world::{derive_seed, SeedPurpose};

use crate::selection::config::{PlanConfig, Schedule};
use crate::selection::report::{Certificate, GainBound, PlanReport, PolicyFile, Round};
use crate::training::lstm::Lstm;
use crate::progress::Progress;
use crate::training::scorer::evaluate_on_pool;
use crate::training::episodes::Pool;
use crate::execution::{Executor, Local};
use crate::training::train::median;
use crate::training::weights::{self, WeightsInfo};

/// Runs IMAS² into `dir`, training in this process. With `resume`, reuses the checkpoints a previous run
/// with the same scenario and configuration left there.
pub fn plan(dir: &Path, scenario: &Scenario, config: &PlanConfig, resume: bool, progress: &dyn Progress) -> Result<PlanReport> {
    plan_on(&Local, dir, scenario, &Model::new(scenario)?, config, resume, progress)
}

/// [`plan`] on `scenario`'s `model` (made once by the caller, who also needs it), with each round's
/// candidates trained by `executor`. The result does not depend on the executor (but for wall-clock
/// fields).
///
/// # Panics
/// If `model` is not `scenario`'s.
pub fn plan_on(executor: &dyn Executor, dir: &Path, scenario: &Scenario, model: &Model, config: &PlanConfig, resume: bool, progress: &dyn Progress) -> Result<PlanReport> {
    assert_eq!(model.fingerprint(), scenario.fingerprint(), "the model of the scenario planned for");
    let started = Instant::now();
    check_config(model, config)?;
    executor.check(config)?;
    if dir.exists() && !dir.is_dir() {
        bail!("--out {}: a file of that name exists, and the plan needs a directory", dir.display());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // One writer at a time: a second plan (or a resume) of this directory is refused while this one runs.
    let _lock = RunDir::new(dir).lock()?;
    prepare_dir(dir, scenario, config, resume)?;
    // Tasks on other nodes find the directory by its absolute path.
    let dir = &std::fs::canonicalize(dir).with_context(|| format!("--out {}", dir.display()))?;
    let run = RunDir::new(dir);
    let train = config.train;

    let total: u64 = (0..config.k).map(|i| crate::selection::round_iterations_bound(config, config.candidates.len() - i)).sum::<u64>() + (config.refine * config.k * train.iterations) as u64;
    progress.start(total, "");
    let prior = train.objective.prior_entropy_bits(model);
    let mut greedy = Greedy::new(model, &run, config, prior, progress);
    for round in 1..=config.k {
        greedy.round(executor, round)?;
    }
    let Greedy { mut selected, rounds, curves, held_out_entropies, mut ms, .. } = greedy;
    let refinement = crate::selection::refine::refine(model, &run, config, &mut selected, progress)?;
    let sharpening = crate::selection::sharpen::sharpen(model, config, &mut selected)?;
    progress.finish();

    let policies = write_selection(model, &run, config, &selected, &curves)?;
    let final_pool = Pool::generate(model, derive_seed(config.seed, SeedPurpose::Final, 0), &[], 0, config.eval_samples);
    let with: Vec<(usize, &Lstm)> = selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l)).collect();
    let evaluation = Evaluation::from_outcomes(model, train.objective, &evaluate_on_pool(model, train.objective, &final_pool, &with));
    let ids: Vec<u32> = selected.iter().map(|s| s.0).collect();
    let mut report = PlanReport {
        format: "imas2-plan/1".into(),
        scenario: scenario.name.clone(),
        scenario_fingerprint: format!("{:016x}", model.fingerprint()),
        candidates: config.candidates.clone(),
        k: config.k,
        objective: train.objective,
        config: config.clone(),
        selected: ids.clone(),
        placements: crate::deployment::placement::placements(scenario, &ids)?,
        prior_entropy_bits: prior,
        certificate: certificate(prior, &held_out_entropies, config.k, train.objective),
        rounds,
        refinement,
        sharpening,
        evaluation,
        comparison: None,
        policies,
        ms_per_iteration: median(&mut ms),
        wall_seconds: 0.0,
    };
    if let Some(recorded) = finished_report(&run, &report) {
        return Ok(recorded);
    }
    // The trained policies beside the untrained ones of the same sensors, on the final evaluation's episodes.
    let frozen: Vec<Box<dyn crate::policy::SensingPolicy>> = selected.iter().map(|(_, l)| Box::new(crate::training::lstm::FrozenLstm::new(l.clone())) as Box<dyn crate::policy::SensingPolicy>).collect();
    let comparison = crate::policy::untrained::static_baseline(model, &scenario.name, &ids, train.objective, config.eval_samples, config.eval_samples, config.seed, vec![("trained".into(), frozen)], progress)?;
    report.comparison = Some(comparison);
    report.wall_seconds = started.elapsed().as_secs_f64();
    write_atomically(&run.plan_json(), serde_json::to_string_pretty(&report)?.as_bytes())?;
    Ok(report)
}

/// The directory's `plan.json` where it is the report of a finished plan that `made` describes: the
/// same in every field (the rounds and decisions read back from their checkpoints, the policies, the
/// final evaluation computed again) but the comparison, which `made` lacks, and the wall-clock fields.
/// A finished plan resumed (as `imas2 run` resumes whatever its directory holds, before its later
/// stages) then keeps its report as it is, comparison and all: the comparison (a search over static
/// assignments, then the myopic and lookahead policies on every evaluation episode) is made again only
/// when what it is made from changed. A report that does not parse or differs from `made` as written is
/// `None`, and the plan writes it again.
fn finished_report(run: &RunDir, made: &PlanReport) -> Option<PlanReport> {
    let recorded: PlanReport = run.read_json_if_present(&run.plan_json()).ok().flatten()?;
    let comparable = PlanReport { comparison: None, ms_per_iteration: made.ms_per_iteration, wall_seconds: made.wall_seconds, ..recorded.clone() };
    // Compared as written: some fields read back other than they were made (an estimate's sample count).
    let same = serde_json::to_value(&comparable).ok()? == serde_json::to_value(made).ok()?;
    (recorded.comparison.is_some() && same).then_some(recorded)
}

/// The greedy selection as it goes, round after round.
struct Greedy<'a> {
    model: &'a Model,
    run: &'a RunDir,
    config: &'a PlanConfig,
    progress: &'a dyn Progress,
    /// The sensors selected so far, in order, with their policies.
    selected: Vec<(u32, Lstm)>,
    rounds: Vec<Round>,
    /// `training_curves.csv`.
    curves: String,
    /// The objective before the next round: the last winner's score, or the prior.
    previous: f64,
    /// One set of held-out episodes for every round, so that consecutive rounds pair.
    held_out_pool: Pool,
    /// Each round's selection so far on the held-out episodes, per episode.
    held_out_entropies: Vec<Vec<f64>>,
    /// Every candidate's median ms per iteration.
    ms: Vec<f64>,
    /// Every candidate's network at the end of the previous round (`halving-warm`'s starts).
    last_round: Vec<(u32, Lstm)>,
    starts: crate::selection::round::StartCache,
    /// Each candidate's gain when it was last scored (lazy skipping's bounds).
    bounds: std::collections::BTreeMap<u32, GainBound>,
}

impl<'a> Greedy<'a> {
    fn new(model: &'a Model, run: &'a RunDir, config: &'a PlanConfig, prior: f64, progress: &'a dyn Progress) -> Self {
        let held_out_pool = Pool::generate(model, derive_seed(config.seed, SeedPurpose::HeldOut, 0), &[], 0, config.eval_samples);
        Greedy {
            model,
            run,
            config,
            progress,
            selected: Vec::new(),
            rounds: Vec::new(),
            curves: String::from("round,sensor,iteration,entropy_bits\n"),
            previous: prior,
            held_out_pool,
            held_out_entropies: Vec::new(),
            ms: Vec::new(),
            last_round: Vec::new(),
            starts: Default::default(),
            bounds: Default::default(),
        }
    }

    /// Round `round`: its candidates trained by `executor` under the plan's schedule, the best selected.
    fn round(&mut self, executor: &dyn Executor, round: usize) -> Result<()> {
        let (model, run, config, progress, train) = (self.model, self.run, self.config, self.progress, self.config.train);
        let frozen: Vec<(usize, &Lstm)> = self.selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l)).collect();
        let remaining: Vec<u32> = config.candidates.iter().copied().filter(|c| !self.selected.iter().any(|s| s.0 == *c)).collect();
        let eval_pool = crate::selection::round::eval_pool(model, config, &frozen);
        let (remaining, screening) = match config.shortlist {
            Some(keep) if remaining.len() > keep => {
                progress.set_message(&format!("round {round}/{}: screening {} candidates", config.k, remaining.len()));
                crate::selection::round::shortlist(model, train.objective, &eval_pool, &remaining, keep)
            }
            _ => (remaining, Vec::new()),
        };
        progress.set_message(&format!("round {round}/{}: {} candidates", config.k, remaining.len()));
        // A round whose checkpoints are all there, or whose candidates train elsewhere, needs no training episodes here.
        let all_done = remaining.iter().all(|&c| run.checkpoint(round, c).1.exists());
        let train_episodes = (!all_done && executor.trains_here()).then(|| crate::selection::round::train_episodes(model, config, round, &frozen));
        let context = crate::selection::round::RoundContext { model, run, config, round, eval_pool: &eval_pool, train_episodes: train_episodes.as_ref(), starts: &self.starts, progress };
        let lazy = config.lazy_margin_bits.map(|margin_bits| crate::selection::halving::Lazy { base_bits: self.previous, margin_bits, bounds: &self.bounds });
        let (results, skipped) = crate::selection::run_round(&context, executor, &remaining, &self.selected, &self.last_round, lazy.as_ref())?;
        for (score, _, _) in &results {
            let (iteration, entropy_bits) = match score.cuts.first() {
                Some(cut) => (cut.iteration, cut.entropy_bits),
                None => (score.iterations.unwrap_or(train.iterations), score.entropy_bits),
            };
            self.bounds.insert(score.sensor, GainBound { round, iteration, gain_bits: self.previous - entropy_bits });
        }
        let done: u64 = results.iter().map(|r| r.0.iterations.unwrap_or(train.iterations) as u64).sum();
        // The bar's total assumed the most a race can train.
        progress.advance(crate::selection::round_iterations_bound(config, remaining.len()).saturating_sub(done));
        let best = results
            .iter()
            .enumerate()
            .filter(|r| r.1 .0.dropped.is_none())
            .min_by(|a, b| a.1 .0.entropy_bits.total_cmp(&b.1 .0.entropy_bits).then(a.1 .0.sensor.cmp(&b.1 .0.sensor)))
            .map(|(i, _)| i)
            .expect("at least one candidate remains");
        for (score, curve, _) in &results {
            self.ms.push(score.ms_per_iteration);
            for (it, h) in curve.iter().enumerate() {
                self.curves.push_str(&format!("{round},{},{it},{h}\n", score.sensor));
            }
        }
        let chosen = results[best].0.clone();
        let candidates = results.iter().map(|r| r.0.clone()).collect();
        self.last_round = results.into_iter().map(|r| (r.0.sensor, r.2)).collect();
        self.selected.push((chosen.sensor, self.last_round[best].1.clone()));
        let held_out = self.score_held_out();
        self.rounds.push(Round { round, chosen: chosen.sensor, entropy_bits: chosen.entropy_bits, gain_bits: self.previous - chosen.entropy_bits, held_out: Some(held_out), candidates, skipped, screening });
        self.previous = chosen.entropy_bits;
        Ok(())
    }

    /// The selection so far on the held-out episodes.
    fn score_held_out(&mut self) -> Estimate {
        let (model, objective) = (self.model, self.config.train.objective);
        let with: Vec<(usize, &Lstm)> = self.selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l)).collect();
        let outcomes = evaluate_on_pool(model, objective, &self.held_out_pool, &with);
        let e = Evaluation::from_outcomes(model, objective, &outcomes);
        self.held_out_entropies.push(outcomes.iter().map(|o| o.entropy_bits).collect::<Vec<f64>>());
        Estimate { mean: e.entropy_bits, std_error: e.std_error, samples: e.samples }
    }
}

/// Writes the selected policies, the training curves and the warm starts' curves, and records their
/// digests; returns the policies' entries.
fn write_selection(model: &Model, run: &RunDir, config: &PlanConfig, selected: &[(u32, Lstm)], curves: &str) -> Result<Vec<PolicyFile>> {
    let mut policies = Vec::new();
    let mut written = Vec::new();
    for (id, lstm) in selected {
        let rel = RunDir::policy_name(*id);
        weights::save(&run.policy(*id), lstm, &WeightsInfo { sensor: *id, scenario_fingerprint: model.fingerprint(), shape: lstm.shape() })?;
        policies.push(PolicyFile { sensor: *id, weights: rel });
        written.push(run.policy(*id));
    }
    write_atomically(&run.training_curves_csv(), curves.as_bytes())?;
    written.push(run.training_curves_csv());
    if write_warm_start_curves(run, &config.candidates)? {
        written.push(run.warm_start_curves_csv());
    }
    // Every later stage checks what it reads of these against the digests recorded here.
    run.record(&written)?;
    Ok(policies)
}

fn check_config(model: &Model, config: &PlanConfig) -> Result<()> {
    if config.candidates.is_empty() {
        bail!("--candidates: no candidate sensor");
    }
    if config.k == 0 || config.k > config.candidates.len() {
        bail!("--k: {} is outside 1..={} (the number of candidates)", config.k, config.candidates.len());
    }
    for c in &config.candidates {
        if model.sensor_index(*c).is_none() {
            bail!("--candidates: the scenario has no sensor {c}");
        }
    }
    if config.eval_samples < 2 {
        bail!("--eval-samples must be at least 2");
    }
    if let Some(margin) = config.lazy_margin_bits {
        if config.schedule == Schedule::Full {
            bail!("--lazy applies to a halving schedule (--schedule halving or halving-warm): it skips candidates of a race");
        }
        if !margin.is_finite() || margin < 0.0 {
            bail!("--lazy: the margin must be a number of bits, at least 0 (got {margin})");
        }
    }
    if config.shortlist == Some(0) {
        bail!("--shortlist: a round must train at least 1 candidate (got 0)");
    }
    if config.schedule != Schedule::Full && config.train.keep_warm_start {
        bail!("--keep-warm-start applies to --schedule full only (a halving race warm-starts from the previous round instead)");
    }
    config.train.check().map_err(anyhow::Error::msg)
}

/// `name: was → now` for every leaf setting that differs between two configurations.
fn differing_settings(old: &serde_json::Value, new: &serde_json::Value, prefix: &str) -> Vec<String> {
    match (old, new) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            let null = serde_json::Value::Null;
            keys.into_iter()
                .flat_map(|k| differing_settings(a.get(k).unwrap_or(&null), b.get(k).unwrap_or(&null), &if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }))
                .collect()
        }
        (a, b) if a == b => Vec::new(),
        (a, b) => vec![format!("{prefix} was {a}, now {b}")],
    }
}

/// The settings `dir`'s plan was started or last resumed with (its `config.json`), if it holds one: a
/// resume without `--refine` or `--shortlist` goes on with its values, not with today's defaults.
pub fn recorded_config(dir: &Path) -> Result<Option<PlanConfig>> {
    let run = RunDir::new(dir);
    let path = run.config_json();
    if !path.exists() {
        return Ok(None);
    }
    Ok(Some(run.read_recorded_json(&path, "written by imas2 plan")?))
}

/// What `dir` holds of a plan but its settings (`config.json`): the scenario and the manifest (a plan
/// writes them with its settings, before anything else), the report, the policies, and with `resume`
/// checkpoints and Slurm's files too.
fn plan_files_without_config(run: &RunDir, resume: bool) -> Vec<PathBuf> {
    let mut paths = vec![run.scenario_toml(), run.manifest_json(), run.plan_json(), run.root().join("policies")];
    if resume {
        paths.extend([run.root().join("checkpoints"), run.root().join("slurm")]);
    }
    paths.into_iter().filter(|p| p.exists()).collect()
}

/// Creates the directory, or on `resume` checks that it holds the same plan.
fn prepare_dir(dir: &Path, scenario: &Scenario, config: &PlanConfig, resume: bool) -> Result<()> {
    let run = RunDir::new(dir);
    let config_path = run.config_json();
    let config_json = serde_json::to_string_pretty(config)?;
    let scenario_toml = scenario.to_toml();
    if config_path.exists() {
        if !resume {
            bail!("{} already holds a plan: pass --resume to continue it, or choose another --out", dir.display());
        }
        let old: PlanConfig = run.read_recorded_json(&config_path, "written by imas2 plan")?;
        // The refinement runs after every round and its pass `p` reads only passes before it, so a
        // finished or interrupted plan may be resumed with more or fewer refinement passes.
        if (PlanConfig { refine: config.refine, ..old.clone() }) != *config {
            let differ = differing_settings(&serde_json::to_value(&old)?, &serde_json::to_value(config)?, "");
            bail!("--resume: {} was started with other settings ({}): {}; use the same arguments or another --out", dir.display(), config_path.display(), differ.join(", "));
        }
        let old_scenario = String::from_utf8(run.read_recorded(&run.scenario_toml(), "written by imas2 plan")?).with_context(|| format!("reading {}", run.scenario_toml().display()))?;
        if Scenario::from_toml(&old_scenario).with_context(|| format!("reading {}", run.scenario_toml().display()))?.fingerprint() != scenario.fingerprint() {
            bail!("--resume: {} was started for another scenario", dir.display());
        }
        if old.refine != config.refine {
            // The policies are about to change: what was made from the old ones would no longer match.
            if let Some(made) = [run.fidelity_json(), run.simulation_json()].into_iter().find(|p| p.exists()) {
                bail!("--resume with --refine {} (it was {}): {} holds {}, made from the policies this would change; use another --out", config.refine, old.refine, dir.display(), made.display());
            }
            write_atomically(&config_path, config_json.as_bytes())?;
            run.record(&[config_path])?;
        }
        return Ok(());
    }
    let found = plan_files_without_config(&run, resume);
    if !found.is_empty() {
        let found: Vec<String> = found.iter().map(|p| p.display().to_string()).collect();
        bail!(
            "{}{}: {} is missing, but the directory holds a plan's files ({}): the settings they were made with are unknown; use another --out",
            if resume { "--resume: " } else { "" },
            dir.display(),
            config_path.display(),
            found.join(", ")
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomically(&run.scenario_toml(), scenario_toml.as_bytes())?;
    write_atomically(&config_path, config_json.as_bytes())?;
    run.record(&[run.scenario_toml(), config_path])?;
    Ok(())
}

/// The certificate from the held-out entropies of every round's selection
/// (`held_out[i][e]`: round `i + 1`, episode `e`, all rounds on the same
/// episodes) and the exact prior.
fn certificate(prior: f64, held_out: &[Vec<f64>], k: usize, objective: Objective) -> Certificate {
    // Per episode, the gain of round i: the entropy before it minus after it.
    let per_episode: Vec<Vec<f64>> = (0..held_out.len())
        .map(|i| held_out[i].iter().enumerate().map(|(e, h)| if i == 0 { prior - h } else { held_out[i - 1][e] - h }).collect())
        .collect();
    let gains: Vec<Estimate> = per_episode.iter().map(|g| Estimate::of(g.iter().copied())).collect();
    let increases: Vec<Estimate> = per_episode.windows(2).map(|w| Estimate::paired_difference(&w[1], &w[0])).collect();
    let points: Vec<f64> = gains.iter().map(|g| g.mean).collect();
    let bound = (k as f64 + 1.0) / k as f64;
    let ratios: Vec<Option<f64>> = points.windows(2).map(|w| (w[1] > 0.0).then(|| w[0] / w[1])).collect();
    let non_increasing = points.windows(2).all(|w| w[1] <= w[0]);
    let holds = points.iter().all(|&g| g > 0.0) && ratios.iter().all(|r| r.is_some_and(|r| r <= bound));
    let verdict = if increases.iter().any(Estimate::clearly_positive) {
        "violated"
    } else if increases.iter().any(|d| d.mean > 0.0) {
        "inconclusive"
    } else {
        "holds"
    };
    let statement = objective.certificate_statement(holds);
    Certificate { gains_non_increasing: non_increasing, ratio_bound: bound, ratios, holds, statement, held_out_gains: gains, gain_increases: increases, non_increasing_verdict: verdict.into() }
}

/// Reads a finished plan's report and scenario (checked against each other).
pub fn read_plan(dir: &Path) -> Result<(PlanReport, Scenario)> {
    let run = RunDir::new(dir);
    let report: PlanReport = run.read_json(&run.plan_json(), "run `imas2 plan` first")?;
    Ok((report, run.read_scenario()?))
}

/// A finished plan: its report, its scenario and the selected sensors' policies (id, network).
pub type LoadedPlan = (PlanReport, Scenario, Vec<(u32, Lstm)>);

/// Loads a finished plan: its report, scenario and selected policies.
pub fn load_plan(dir: &Path) -> Result<LoadedPlan> {
    let (report, scenario) = read_plan(dir)?;
    let mut policies = Vec::new();
    let run = RunDir::new(dir);
    for p in &report.policies {
        // `read_scenario` checked that the policies are those of `selected`, each at its own path.
        let path = run.policy(p.sensor);
        let bytes = run.read_recorded(&path, "written by imas2 plan")?;
        let (lstm, info) = weights::from_bytes(&bytes).with_context(|| format!("weights file {}", path.display()))?;
        if info.sensor != p.sensor || info.scenario_fingerprint != scenario.fingerprint() {
            bail!("{}: weights belong to sensor {} of scenario {:016x}", p.weights, info.sensor, info.scenario_fingerprint);
        }
        policies.push((p.sensor, lstm));
    }
    Ok((report, scenario, policies))
}

/// Evaluates a plan's policies on `samples` episodes of `seed`.
pub fn evaluate_plan(scenario: &Scenario, policies: &[(u32, Lstm)], objective: Objective, samples: usize, seed: u64) -> Result<Evaluation> {
    let model = Model::new(scenario)?;
    Ok(Evaluation::from_outcomes(&model, objective, &plan_outcomes(&model, policies, objective, samples, seed)?))
}

/// The per-episode outcomes behind [`evaluate_plan`], in episode order.
pub fn plan_outcomes(model: &Model, policies: &[(u32, Lstm)], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>> {
    let pool = Pool::generate(model, seed, &[], 0, samples);
    let with: Vec<(usize, &Lstm)> = policies
        .iter()
        .map(|(id, l)| Ok((model.sensor_index(*id).with_context(|| format!("the scenario has no sensor {id}"))?, l)))
        .collect::<Result<_>>()?;
    Ok(evaluate_on_pool(model, objective, &pool, &with))
}

/// Gathers the candidates' warm-start curves (`checkpoints/warm-start/`) into `warm_start_curves.csv`,
/// in candidate order; writes nothing when no candidate had one. Whether it wrote the file.
fn write_warm_start_curves(run: &RunDir, candidates: &[u32]) -> Result<bool> {
    let mut csv = String::from("sensor,iteration,entropy_bits\n");
    let mut any = false;
    for &c in candidates {
        let path = run.warm_start_curve(c);
        if !path.exists() {
            continue;
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        for (n, line) in text.lines().enumerate().skip(1) {
            // Checked here, where the file can be named: a damaged one would otherwise surface in the report.
            let point = line.split_once(',').and_then(|(it, h)| Some((it.parse::<usize>().ok()?, h.parse::<f64>().ok()?)));
            if point.is_none_or(|(_, h)| !h.is_finite()) {
                bail!("{} line {}: {line:?} is not `iteration,entropy_bits`; delete the file (the report then lacks sensor {c}'s warm start)", path.display(), n + 1);
            }
            csv.push_str(&format!("{c},{line}\n"));
        }
        any = true;
    }
    if any {
        write_atomically(&run.warm_start_curves_csv(), csv.as_bytes())?;
    }
    Ok(any)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The candidates' warm-start curves are gathered in candidate order; a damaged one is named.
    #[test]
    fn warm_start_curves_are_gathered_and_a_damaged_one_is_named() {
        let dir = std::env::temp_dir().join(format!("imas2-warm-curves-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let run = RunDir::new(&dir);
        std::fs::create_dir_all(run.warm_start_curve(0).parent().unwrap()).unwrap();
        std::fs::write(run.warm_start_curve(5), "iteration,entropy_bits\n0,0.9\n3,0.8\n").unwrap();
        std::fs::write(run.warm_start_curve(2), "iteration,entropy_bits\n0,0.7\n").unwrap();
        write_warm_start_curves(&run, &[5, 2, 7]).unwrap();
        assert_eq!(std::fs::read_to_string(run.warm_start_curves_csv()).unwrap(), "sensor,iteration,entropy_bits\n5,0,0.9\n5,3,0.8\n2,0,0.7\n");
        std::fs::write(run.warm_start_curve(2), "iteration,entropy_bits\n0,0.7\n1,0.6\n2,NaN\n").unwrap();
        let e = write_warm_start_curves(&run, &[5, 2]).unwrap_err().to_string();
        assert!(e.contains("sensor-2.csv line 4") && e.contains("delete the file"), "{e}");
        std::fs::write(run.warm_start_curve(2), "iteration,entropy_bits\n0;0.7\n").unwrap();
        assert!(write_warm_start_curves(&run, &[2]).unwrap_err().to_string().contains("line 2"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_round_that_adds_nothing_leaves_a_readable_certificate() {
        // Round 2's sensor changes no episode's entropy: its gain is zero and Δ1 / Δ2 undefined.
        let round_1 = vec![0.5, 0.7, 0.6, 0.4];
        let held_out = vec![round_1.clone(), round_1];
        let c = certificate(1.0, &held_out, 2, Objective::Type);
        assert_eq!(c.ratios, vec![None]);
        assert!(!c.holds && c.gains_non_increasing);
        let json = serde_json::to_string(&c).unwrap();
        assert!(json.contains("\"ratios\":[null]"), "{json}");
        assert_eq!(serde_json::from_str::<Certificate>(&json).unwrap(), c);
        // Positive gains give their ratio.
        let c = certificate(1.0, &[vec![0.5, 0.5], vec![0.25, 0.25]], 2, Objective::Type);
        assert_eq!(c.ratios, vec![Some(2.0)]);
        assert!(!c.holds, "2 is above the bound 1.5");
    }
}
