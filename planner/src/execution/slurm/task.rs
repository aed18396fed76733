//! The task side of the Slurm executor: `imas2 plan-task`, which trains one candidate of a round (or
//! of a race's slice) from the inputs the coordinator wrote and writes its result.
//!
//! Not for submitting or watching tasks (the coordinator, [`super`]).

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::scenario::Scenario;

use super::{RoundInputs, UNSEEN};
use crate::progress::Quiet;
use crate::selection::config::PlanConfig;
use crate::selection::round::{train_candidate, train_episodes, RoundContext, StartCache};
use crate::training::episodes::{Episodes, Pool};
use crate::training::lstm::Lstm;
use crate::training::weights::{self, WeightsInfo};

/// The node this process runs on, for errors.
fn node_name() -> String {
    std::env::var("SLURMD_NODENAME").ok().or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok().map(|h| h.trim().to_string())).unwrap_or_else(|| "this node".into())
}

/// `imas2 plan-task`: trains candidate `sensor` of round `round` of the plan in `dir` and writes its
/// checkpoint (nothing when it is there already), or with `cut`, trains it to that cut of the round's halving
/// race and writes its slice result. Returns the candidate's objective on the round's evaluation episodes,
/// bits.
pub fn run_task(dir: &Path, round: usize, sensor: u32, cut: Option<usize>) -> Result<f64> {
    let run = RunDir::new(dir);
    let files = run.slurm_files(round);
    let inputs_path = files.inputs();
    if !inputs_path.exists() {
        bail!("{} is not there on node {}: {UNSEEN}", inputs_path.display(), node_name());
    }
    let config: PlanConfig = run.read_recorded_json(&run.config_json(), "written by imas2 plan")?;
    let text = String::from_utf8(run.read_recorded(&run.scenario_toml(), "written by imas2 plan")?).with_context(|| format!("{}", run.scenario_toml().display()))?;
    let scenario = Scenario::from_toml(&text).with_context(|| format!("{}", run.scenario_toml().display()))?;
    let model = Model::new(&scenario)?;
    let inputs: RoundInputs = run.read_json(&inputs_path, "written by imas2 plan --executor slurm")?;
    let fingerprint = format!("{:016x}", model.fingerprint());
    if inputs.round != round || inputs.scenario_fingerprint != fingerprint {
        bail!("{}: the inputs of round {} of scenario {}, not of round {round} of {fingerprint}", inputs_path.display(), inputs.round, inputs.scenario_fingerprint);
    }
    if !inputs.candidates.contains(&sensor) {
        bail!("sensor {sensor} is not a candidate of round {round} (its candidates are {:?})", inputs.candidates);
    }
    if (cut.is_some()) == (config.schedule == crate::selection::config::Schedule::Full) {
        bail!("--cut applies to the halving schedules' races, and this plan's schedule is {}", config.schedule.name());
    }
    let starts = StartCache::default();
    let start_path = run.slurm_start(sensor);
    if start_path.exists() {
        starts.lock().expect("not poisoned").insert(sensor, load_weights(&start_path, sensor, &model)?);
    }
    let pool = |path: std::path::PathBuf| -> Result<Pool> {
        Pool::from_bytes(&shared::run::read(&path, Some("written by imas2 plan --executor slurm"))?, &model).map_err(|e| anyhow!("{}: {e}", path.display()))
    };
    let selected: Vec<usize> = inputs.selected.iter().map(|&id| model.sensor_index(id).with_context(|| format!("the scenario has no sensor {id}"))).collect::<Result<_>>()?;
    // Without the round's training pool (too many episodes to hold), this task samples them from the frozen networks.
    let pooled = files.train_pool().exists();
    let frozen: Vec<Lstm> = match pooled {
        true => Vec::new(),
        false => inputs.selected.iter().map(|&id| load_weights(&files.frozen(id), id, &model)).collect::<Result<_>>()?,
    };
    let train = match pooled {
        true => Episodes::of_pool(&model, pool(files.train_pool())?),
        false => train_episodes(&model, &config, round, &selected.iter().copied().zip(&frozen).collect::<Vec<_>>()),
    };
    let eval = pool(files.eval_pool())?;
    if train.sensors() != selected || eval.sensors() != selected {
        bail!("{}: the round's episodes were not recorded with the sensors selected before it", files.dir().display());
    }
    let context = RoundContext { model: &model, run: &run, config: &config, round, eval_pool: &eval, train_episodes: Some(&train), starts: &starts, progress: &Quiet };
    let entropy_bits = match cut {
        None => train_candidate(&context, sensor)?.0.entropy_bits,
        Some(cut) => {
            let warm_path = files.warm(sensor);
            let warm = if warm_path.exists() { Some(load_weights(&warm_path, sensor, &model)?) } else { None };
            let slice = crate::selection::slice::train_slice(&context, &inputs.candidates, sensor, cut, warm)?;
            write_atomically(&run.slurm_slice(round, sensor, cut), &slice.to_bytes())?;
            shared::world::Evaluation::from_outcomes(&model, config.train.objective, &slice.outcomes).entropy_bits
        }
    };
    if !start_path.exists() {
        if let Some(lstm) = starts.lock().expect("not poisoned").get(&sensor) {
            weights::save(&start_path, lstm, &WeightsInfo { sensor, scenario_fingerprint: model.fingerprint(), shape: lstm.shape() })?;
        }
    }
    Ok(entropy_bits)
}

/// A weights file that must be `sensor`'s of this scenario.
fn load_weights(path: &Path, sensor: u32, model: &Model) -> Result<Lstm> {
    let (lstm, info) = weights::load(path)?;
    if info.sensor != sensor || info.scenario_fingerprint != model.fingerprint() {
        bail!("{}: weights of sensor {} of scenario {:016x}, not of sensor {sensor} here; delete it to make it again", path.display(), info.sensor, info.scenario_fingerprint);
    }
    Ok(lstm)
}
