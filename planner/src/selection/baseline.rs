//! Baselines: independent policy gradient (IPG) on a given set, set
//! selectors, and brute force over every set for small instances.

use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::ViewAction;
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::scenario::Scenario;
use shared::world::{Evaluation, Score};
use shared::world::{derive_seed, SeedPurpose};

use crate::training::lstm::Lstm;
use crate::selection::plan::plan;
use crate::selection::config::{PlanConfig, Schedule};
use crate::progress::Progress;
use crate::training::scorer::evaluate_on_pool;
use crate::training::episodes::{Episodes, Pool};
use crate::training::train::train_independent;
use crate::training::config::{Estimator, TrainConfig};
use crate::training::weights::{self, WeightsInfo};


/// How a baseline picks its set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selector {
    /// `k` candidates drawn uniformly without replacement, from the seed.
    Random,
    /// Greedy maximum coverage: repeatedly the candidate whose four views add the most free cells not yet covered (ties: lower id).
    Visibility,
}

impl Selector {
    /// Every selector.
    pub const ALL: [Selector; 2] = [Selector::Random, Selector::Visibility];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Selector::Random => "random",
            Selector::Visibility => "visibility",
        }
    }
}

/// Picks `k` of `candidates`.
pub fn select(scenario: &Scenario, candidates: &[u32], k: usize, selector: Selector, seed: u64) -> Result<Vec<u32>> {
    if k == 0 || k > candidates.len() {
        bail!("--k: {k} is outside 1..={}", candidates.len());
    }
    let model = Model::new(scenario)?;
    match selector {
        Selector::Random => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(seed, SeedPurpose::RandomSelector, 0));
            let mut pool = candidates.to_vec();
            for i in 0..k {
                let j = rng.random_range(i..pool.len());
                pool.swap(i, j);
            }
            pool.truncate(k);
            Ok(pool)
        }
        Selector::Visibility => {
            let coverage = |id: u32| -> BTreeSet<u16> {
                let s = &model.sensors()[model.sensor_index(id).expect("checked ids")];
                ViewAction::ALL.iter().flat_map(|&a| s.view_cells(a).iter().copied()).collect()
            };
            let mut covered = BTreeSet::new();
            let mut chosen: Vec<u32> = Vec::new();
            for _ in 0..k {
                let best = candidates
                    .iter()
                    .filter(|c| !chosen.contains(c))
                    .map(|&c| (coverage(c).difference(&covered).count(), std::cmp::Reverse(c)))
                    .max()
                    .expect("k <= candidates")
                    .1
                     .0;
                covered.extend(coverage(best));
                chosen.push(best);
            }
            Ok(chosen)
        }
    }
}

/// `baseline.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineReport {
    /// `ipg`.
    pub method: String,
    /// Scenario name.
    pub scenario: String,
    /// Scenario fingerprint, hex.
    pub scenario_fingerprint: String,
    /// `fixed` (given on the command line), `random` or `visibility`.
    pub selector: String,
    /// The sensors trained.
    pub set: Vec<u32>,
    /// Training settings.
    pub config: TrainConfig,
    /// Seed.
    pub seed: u64,
    /// The trained set on the final evaluation episodes (the same episodes a plan with this seed uses).
    pub evaluation: Evaluation,
    /// Joint training estimate per iteration, bits.
    pub curve: Vec<f64>,
    /// Median ms per iteration (all policies together).
    pub ms_per_iteration: f64,
    /// Wall time, s.
    pub wall_seconds: f64,
}

/// Trains `set` by IPG and evaluates it; writes `baseline.json`, the policies and the curve to `out` if given.
#[allow(clippy::too_many_arguments)]
pub fn ipg(
    out: Option<&Path>,
    scenario: &Scenario,
    set: &[u32],
    selector: &str,
    config: &TrainConfig,
    eval_samples: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<BaselineReport> {
    progress.start(config.iterations as u64, &format!("IPG {set:?}"));
    let report = ipg_in_phase(out, scenario, set, selector, config, eval_samples, seed, progress)?;
    progress.finish();
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn ipg_in_phase(
    out: Option<&Path>,
    scenario: &Scenario,
    set: &[u32],
    selector: &str,
    config: &TrainConfig,
    eval_samples: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<BaselineReport> {
    let started = Instant::now();
    let model = Model::new(scenario)?;
    if set.is_empty() {
        bail!("the IPG set is empty");
    }
    if let Err(e) = config.check() {
        bail!("{e}");
    }
    if config.estimator == Estimator::Counterfactual {
        bail!("--estimator counterfactual plays one trained sensor's episodes again and IPG trains every sensor at once: choose paper, baseline or stepwise");
    }
    let positions: Vec<usize> = set
        .iter()
        .map(|&id| model.sensor_index(id).ok_or_else(|| anyhow::anyhow!("the scenario has no sensor {id}")))
        .collect::<Result<_>>()?;
    let robot = Episodes::new(&model, derive_seed(seed, SeedPurpose::Train, 0), &[], config.iterations * config.samples, config.samples);
    let trained = train_independent(&model, &robot, &positions, config, derive_seed(seed, SeedPurpose::Init, 0), &|| progress.advance(1));
    let final_pool = Pool::generate(&model, derive_seed(seed, SeedPurpose::Final, 0), &[], 0, eval_samples);
    let with: Vec<(usize, &Lstm)> = positions.iter().copied().zip(trained.iter().map(|t| &t.lstm)).collect();
    let evaluation = Evaluation::from_outcomes(&model, config.objective, &evaluate_on_pool(&model, config.objective, &final_pool, &with));
    let report = BaselineReport {
        method: "ipg".into(),
        scenario: scenario.name.clone(),
        scenario_fingerprint: format!("{:016x}", model.fingerprint()),
        selector: selector.into(),
        set: set.to_vec(),
        config: *config,
        seed,
        evaluation,
        curve: trained[0].curve.clone(),
        ms_per_iteration: trained[0].ms_per_iteration,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    if let Some(dir) = out {
        let run = RunDir::new(dir);
        for (id, t) in set.iter().zip(&trained) {
            let info = WeightsInfo { sensor: *id, scenario_fingerprint: model.fingerprint(), shape: t.lstm.shape() };
            weights::save(&run.policy(*id), &t.lstm, &info)?;
        }
        let mut csv = String::from("iteration,entropy_bits\n");
        for (i, h) in report.curve.iter().enumerate() {
            csv.push_str(&format!("{i},{h}\n"));
        }
        write_atomically(&run.baseline_curve_csv(), csv.as_bytes())?;
        run.write_json(&run.baseline_json(), &report)?;
        // The baseline's directory has a manifest of its own: `report` checks what it reads of it.
        let mut written: Vec<std::path::PathBuf> = set.iter().map(|id| run.policy(*id)).collect();
        written.extend([run.baseline_curve_csv(), run.baseline_json()]);
        run.record(&written)?;
    }
    Ok(report)
}

/// One set of the brute force.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetScore {
    /// The set.
    pub set: Vec<u32>,
    /// Its IPG-trained policies on the final evaluation episodes.
    #[serde(flatten)]
    pub score: Score,
}

/// `brute-force.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BruteForceReport {
    /// Scenario name.
    pub scenario: String,
    /// Candidates.
    pub candidates: Vec<u32>,
    /// Set size.
    pub k: usize,
    /// Every k-subset, lexicographic.
    pub sets: Vec<SetScore>,
    /// The best set found.
    pub best_set: Vec<u32>,
    /// Its objective, bits.
    pub best_entropy_bits: f64,
    /// IMAS²'s selection with the same budgets and seed.
    pub greedy_set: Vec<u32>,
    /// Its objective on the same evaluation episodes, bits.
    pub greedy_entropy_bits: f64,
    /// Objective with no sensor, bits.
    pub prior_entropy_bits: f64,
    /// `(prior − greedy) / (prior − best IPG set)`; above 1 when IMAS² beats every IPG-trained set.
    pub greedy_to_best_ipg_ratio: f64,
    /// `(prior − greedy) / (prior − best found)`, the best found being the better of the best IPG set
    /// and IMAS²'s own selection: the greedy share of the best entropy reduction known.
    pub greedy_to_optimum_ratio: f64,
}

/// IPG on every `k`-subset of `candidates`, and IMAS² (into `out/imas2`) for comparison.
#[allow(clippy::too_many_arguments)]
pub fn brute_force(
    out: &Path,
    scenario: &Scenario,
    candidates: &[u32],
    k: usize,
    config: &TrainConfig,
    eval_samples: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<BruteForceReport> {
    if k == 0 || k > candidates.len() {
        bail!("--k: {k} is outside 1..={}", candidates.len());
    }
    let n = candidates.len();
    let subsets: Vec<Vec<u32>> = (0u64..1 << n)
        .filter(|m| m.count_ones() as usize == k)
        .map(|m| (0..n).filter(|i| m & (1 << i) != 0).map(|i| candidates[i]).collect())
        .collect();
    let mut subsets = subsets;
    subsets.sort();
    let greedy = plan(
        &out.join("imas2"),
        scenario,
        &PlanConfig { candidates: candidates.to_vec(), k, train: *config, eval_samples, seed, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None },
        true,
        progress,
    )?;
    progress.start((subsets.len() * config.iterations) as u64, &format!("IPG on {} sets", subsets.len()));
    let sets: Vec<SetScore> = subsets
        .par_iter()
        .map(|set| {
            let r = ipg_in_phase(None, scenario, set, "fixed", config, eval_samples, seed, progress)?;
            Ok(SetScore { set: set.clone(), score: (&r.evaluation).into() })
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let best = sets.iter().min_by(|a, b| a.score.entropy_bits.total_cmp(&b.score.entropy_bits)).expect("at least one set");
    let model = Model::new(scenario)?;
    let prior = config.objective.prior_entropy_bits(&model);
    // The optimum is at least as good as the greedy selection itself.
    let optimum = best.score.entropy_bits.min(greedy.evaluation.entropy_bits);
    let report = BruteForceReport {
        scenario: scenario.name.clone(),
        candidates: candidates.to_vec(),
        k,
        best_set: best.set.clone(),
        best_entropy_bits: best.score.entropy_bits,
        greedy_set: greedy.selected.clone(),
        greedy_entropy_bits: greedy.evaluation.entropy_bits,
        prior_entropy_bits: prior,
        greedy_to_best_ipg_ratio: (prior - greedy.evaluation.entropy_bits) / (prior - best.score.entropy_bits),
        greedy_to_optimum_ratio: (prior - greedy.evaluation.entropy_bits) / (prior - optimum),
        sets,
    };
    write_atomically(&out.join("brute-force.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    Ok(report)
}
