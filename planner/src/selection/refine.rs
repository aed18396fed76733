//! Block-coordinate refinement after the greedy rounds (`imas2 plan --refine R`).

use anyhow::Result;
use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::world::{derive_seed, Estimate, Evaluation, Outcome, SeedPurpose};

use crate::training::lstm::Lstm;
use crate::selection::config::PlanConfig;
use crate::selection::report::RefineStep;
use crate::progress::Progress;
use crate::training::scorer::evaluate_on_pool;
use crate::training::episodes::Episodes;
use crate::selection::round::{checksum, read_checkpoint};
use crate::training::train::train_from;
use crate::training::weights::{self, WeightsInfo};

/// A refinement step's record, written after the kept weights; `checksum` as in a round's checkpoint.
#[derive(Serialize, Deserialize)]
struct RefineCheckpoint {
    step: RefineStep,
    checksum: u32,
}

/// `config.refine` passes over the selection: each policy in selection order
/// retrained from its own weights for `N` iterations with all the others
/// frozen, on episodes of its own, and kept when it lowers the joint
/// objective on the evaluation episodes (common to before and after) clearly
/// ([`Estimate::clearly_negative`]). Kept whenever the mean fell, a step is a small change next to its
/// policy, and the evaluation's 2000 episodes (the default) cannot tell most such changes apart: the
/// steps of one pass made three of the four paper worlds worse (+0.0003 to +0.0009 bits, 3–6 paired
/// s.e. on 200,000 fresh episodes; docs/results/policy-quality.md).
pub(crate) fn refine(model: &Model, run: &RunDir, config: &PlanConfig, selected: &mut [(u32, Lstm)], progress: &dyn Progress) -> Result<Vec<RefineStep>> {
    let train = config.train;
    let mut steps = Vec::new();
    for pass in 1..=config.refine {
        for i in 0..selected.len() {
            let id = selected[i].0;
            let sensor = model.sensor_index(id).expect("checked");
            progress.set_message(&format!("refine pass {pass}/{}: sensor {id}", config.refine));
            let (weights_path, json_path) = run.refine_checkpoint(pass, id);
            if json_path.exists() {
                let (cp, lstm): (RefineCheckpoint, Lstm) = read_checkpoint(
                    &weights_path,
                    &json_path,
                    model,
                    id,
                    |cp: &RefineCheckpoint| cp.step.sensor == id && cp.step.pass == pass,
                    |cp| cp.checksum,
                    |cp| serde_json::json!(cp.step),
                )?;
                progress.advance(train.iterations as u64);
                selected[i].1 = lstm;
                steps.push(cp.step);
                continue;
            }
            let others: Vec<(usize, &Lstm)> = selected.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, (id, l))| (model.sensor_index(*id).expect("checked"), l)).collect();
            let episodes = Episodes::new(model, derive_seed(config.seed, SeedPurpose::Refine, ((pass as u64) << 32) | i as u64), &others, train.iterations * train.samples, train.samples);
            let trained = train_from(model, &episodes, sensor, &train, selected[i].1.clone(), &|| progress.advance(1));
            let eval_pool = crate::selection::round::eval_pool(model, config, &others);
            let score = |lstm: &Lstm| evaluate_on_pool(model, train.objective, &eval_pool, &[(sensor, lstm)]);
            let (before, after) = (score(&selected[i].1), score(&trained.lstm));
            let mean = |o: &[Outcome]| Evaluation::from_outcomes(model, train.objective, o).entropy_bits;
            let (before_bits, after_bits) = (mean(&before), mean(&after));
            let difference_std_error = Estimate::paired_difference(&Outcome::entropies(&after), &Outcome::entropies(&before)).std_error;
            let step = RefineStep {
                pass,
                sensor: id,
                before_bits,
                after_bits,
                difference_std_error,
                accepted: Estimate { mean: after_bits - before_bits, std_error: difference_std_error, samples: before.len() }.clearly_negative(),
                final_training_entropy_bits: trained.final_training_entropy_bits(),
            };
            if step.accepted {
                selected[i].1 = trained.lstm;
            }
            let kept = &selected[i].1;
            weights::save(&weights_path, kept, &WeightsInfo { sensor: id, scenario_fingerprint: model.fingerprint(), shape: kept.shape() })?;
            let sum = checksum(&std::fs::read(&weights_path)?, &serde_json::json!(step))?;
            write_atomically(&json_path, &serde_json::to_vec(&RefineCheckpoint { step: step.clone(), checksum: sum })?)?;
            steps.push(step);
        }
    }
    Ok(steps)
}
