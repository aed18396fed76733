//! One greedy round's shared machinery: the candidates' checkpoints, the
//! [`RoundContext`] every schedule trains in, and the paper's full round.
//! The halving race is in [`crate::selection::halving`].

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::world::{derive_seed, Evaluation, Outcome, SeedPurpose};

use crate::training::lstm::Lstm;
use crate::selection::report::CandidateScore;
use crate::selection::config::PlanConfig;
use crate::progress::Progress;
use crate::training::scorer::evaluate_on_pool;
use crate::training::episodes::{Episodes, Pool};
use crate::training::train::train_from;
use crate::training::warm_start::{starting_network_beside, warm_start};
use crate::training::config::Teacher;
use crate::training::weights::{self, WeightsInfo};

/// A trained candidate's record, written after its weights. `checksum` is the
/// CRC-32 of the weights file's bytes followed by the JSON of `round`,
/// `score` and `curve`, so a checkpoint edited, damaged or copied from another
/// sensor or round is refused.
#[derive(Serialize, Deserialize)]
pub(crate) struct Checkpoint {
    round: usize,
    score: CandidateScore,
    curve: Vec<f64>,
    checksum: u32,
}

pub(crate) fn checksum(weights: &[u8], record: &impl Serialize) -> Result<u32> {
    let mut digest = shared::blob::CRC.digest();
    digest.update(weights);
    digest.update(&serde_json::to_vec(record)?);
    Ok(digest.finalize())
}

/// Reads a checkpoint's record and weights, refusing any that does not
/// belong to `sensor` in `round` of this scenario, or whose checksum fails.
pub(crate) fn read_checkpoint<T: serde::de::DeserializeOwned + Serialize>(weights_path: &Path, json_path: &Path, model: &Model, sensor: u32, belongs: impl Fn(&T) -> bool, sum: impl Fn(&T) -> u32, unsummed: impl Fn(&T) -> serde_json::Value) -> Result<(T, Lstm)> {
    let refuse = |why: &str| anyhow::anyhow!("checkpoint {}: {why}; delete it (and its .safetensors) to train that candidate again", json_path.display());
    let record: T = serde_json::from_slice(&std::fs::read(json_path)?).map_err(|e| refuse(&e.to_string()))?;
    if !belongs(&record) {
        return Err(refuse(&format!("it is not the record of sensor {sensor} here")));
    }
    let bytes = std::fs::read(weights_path).with_context(|| format!("reading {}", weights_path.display()))?;
    if checksum(&bytes, &unsummed(&record))? != sum(&record) {
        return Err(refuse("its checksum does not match its weights and scores"));
    }
    let (lstm, info) = weights::load(weights_path)?;
    if info.sensor != sensor || info.scenario_fingerprint != model.fingerprint() {
        return Err(refuse(&format!("its weights belong to sensor {} of scenario {:016x}", info.sensor, info.scenario_fingerprint)));
    }
    Ok((record, lstm))
}


/// What every candidate of one round shares.
pub struct RoundContext<'a> {
    /// The scenario's model.
    pub model: &'a Model,
    /// The plan's run directory.
    pub run: &'a RunDir,
    /// The plan's settings.
    pub config: &'a PlanConfig,
    /// 1-based round.
    pub round: usize,
    /// Episodes scoring every candidate (the frozen sensors recorded).
    pub eval_pool: &'a Pool,
    /// The round's training episodes; `None` when every candidate has its checkpoint.
    pub train_episodes: Option<&'a Episodes<'a>>,
    /// The starting networks made so far, for every round.
    pub starts: &'a StartCache,
    /// Where the round's training reports its iterations.
    pub progress: &'a dyn Progress,
}

/// Each candidate's starting network (the same in every round), made once.
pub type StartCache = std::sync::Mutex<std::collections::BTreeMap<u32, Lstm>>;

/// A candidate's result in one round: its score, training curve and network.
pub type CandidateResult = (CandidateScore, Vec<f64>, Lstm);

impl RoundContext<'_> {
    /// The training episodes.
    ///
    /// # Panics
    /// If the round was started without them (every checkpoint was there).
    pub fn train_episodes(&self) -> &Episodes<'_> {
        self.train_episodes.expect("made when a checkpoint is missing")
    }

    /// The network a candidate starts a round from without a warm start: the same in every round (a
    /// fresh network, imitated when asked for), so it is made once, and its imitation's curve written
    /// to [`RunDir::warm_start_curve`]; with [`Teacher::Team`] beside frozen sensors, imitated on this
    /// round's training episodes, so made each time (and no curve written).
    ///
    /// # Panics
    /// With [`Teacher::Team`] beside frozen sensors, as [`train_episodes`](Self::train_episodes).
    pub fn starting_network(&self, sensor: usize) -> Result<Lstm> {
        let id = self.model.sensors()[sensor].id;
        let train = &self.config.train;
        if train.teacher == Teacher::Team && train.imitate_myopic > 0 && !self.eval_pool.sensors().is_empty() {
            // Beside frozen sensors this warm start depends on them, so it is made per round.
            return Ok(starting_network_beside(self.model, train, sensor, derive_seed(self.config.seed, SeedPurpose::Init, 0), self.train_episodes()));
        }
        if let Some(lstm) = self.starts.lock().expect("no panic while held").get(&id) {
            return Ok(lstm.clone());
        }
        let (lstm, curve) = warm_start(self.model, &self.config.train, sensor, derive_seed(self.config.seed, SeedPurpose::Init, 0), true);
        if !curve.is_empty() {
            let csv: String = std::iter::once("iteration,entropy_bits\n".to_string()).chain(curve.iter().map(|(it, h)| format!("{it},{h}\n"))).collect();
            let path = self.run.warm_start_curve(id);
            std::fs::create_dir_all(path.parent().expect("in checkpoints/")).with_context(|| format!("creating {}", path.display()))?;
            write_atomically(&path, csv.as_bytes())?;
        }
        self.starts.lock().expect("no panic while held").insert(id, lstm.clone());
        Ok(lstm)
    }

    /// `lstm` as the candidate at model position `sensor`, scored on the evaluation episodes.
    pub fn score(&self, sensor: usize, lstm: &Lstm) -> Vec<Outcome> {
        evaluate_on_pool(self.model, self.config.train.objective, self.eval_pool, &[(sensor, lstm)])
    }

    /// The candidate's checkpoint of this round, if one is there (refused when it does not check).
    pub fn read_checkpoint(&self, sensor: u32) -> Result<Option<CandidateResult>> {
        let (weights_path, json_path) = self.run.checkpoint(self.round, sensor);
        if !json_path.exists() {
            return Ok(None);
        }
        let round = self.round;
        let (cp, lstm): (Checkpoint, Lstm) = read_checkpoint(
            &weights_path,
            &json_path,
            self.model,
            sensor,
            |cp: &Checkpoint| cp.round == round && cp.score.sensor == sensor,
            |cp| cp.checksum,
            |cp| serde_json::json!([cp.round, cp.score, cp.curve]),
        )?;
        Ok(Some((cp.score, cp.curve, lstm)))
    }

    /// Writes a finished candidate's checkpoint: its weights, then its record.
    pub fn write_checkpoint(&self, score: &CandidateScore, curve: &[f64], lstm: &Lstm) -> Result<()> {
        let (weights_path, json_path) = self.run.checkpoint(self.round, score.sensor);
        let info = WeightsInfo { sensor: score.sensor, scenario_fingerprint: self.model.fingerprint(), shape: lstm.shape() };
        weights::save(&weights_path, lstm, &info)?;
        let sum = checksum(&std::fs::read(&weights_path)?, &serde_json::json!([self.round, score, curve]))?;
        let cp = Checkpoint { round: self.round, score: score.clone(), curve: curve.to_vec(), checksum: sum };
        Ok(write_atomically(&json_path, &serde_json::to_vec(&cp)?)?)
    }
}

/// The `keep` of `remaining` (ids) whose untrained myopic policy scores best beside the round's frozen
/// sensors on its evaluation episodes (ties: the lower id), in `remaining`'s order, and every
/// candidate's score, best first.
///
/// A key design decision is the myopic policy as the screen: at the sites, where many candidates make
/// training each one costly, the trained policies imitate it and end level with it (within a few
/// thousandths of a bit, docs/results/policy-quality.md), and its batched form scores a candidate for
/// about the cost of a few imitation iterations. It is a heuristic: a candidate whose trained policy
/// would beat the shortlist's by more than its myopic policy trails them is left out.
pub fn shortlist(model: &Model, objective: shared::world::Objective, eval_pool: &Pool, remaining: &[u32], keep: usize) -> (Vec<u32>, Vec<crate::selection::report::ScreenScore>) {
    let mut scores: Vec<crate::selection::report::ScreenScore> = remaining
        .iter()
        .map(|&id| {
            let sensor = model.sensor_index(id).expect("checked");
            let e = Evaluation::from_outcomes(model, objective, &crate::training::scorer::myopic_on_pool(model, objective, eval_pool, sensor));
            crate::selection::report::ScreenScore { sensor: id, myopic_entropy_bits: e.entropy_bits, std_error: e.std_error, shortlisted: false }
        })
        .collect();
    scores.sort_by(|a, b| a.myopic_entropy_bits.total_cmp(&b.myopic_entropy_bits).then(a.sensor.cmp(&b.sensor)));
    scores.iter_mut().take(keep).for_each(|s| s.shortlisted = true);
    let kept = remaining.iter().copied().filter(|id| scores.iter().any(|s| s.sensor == *id && s.shortlisted)).collect();
    (kept, scores)
}

/// The round's training episodes, beside the `frozen` sensors: `N · M` of them, or with
/// [`Teacher::Team`] beside frozen sensors as many as its imitation takes where that is more (it
/// imitates on these episodes). Each episode is the same whatever the count, so the policy gradient's
/// first `N · M` do not depend on it.
pub(crate) fn train_episodes<'a>(model: &'a Model, config: &PlanConfig, round: usize, frozen: &[(usize, &'a Lstm)]) -> Episodes<'a> {
    let train = &config.train;
    let imitation = if train.teacher == Teacher::Team && !frozen.is_empty() { train.imitate_myopic } else { 0 };
    Episodes::new(model, derive_seed(config.seed, SeedPurpose::Train, round as u64), frozen, train.iterations.max(imitation) * train.samples, train.samples)
}

/// The episodes scoring every candidate of a round beside the `frozen` sensors (the same seed in every round).
pub(crate) fn eval_pool(model: &Model, config: &PlanConfig, frozen: &[(usize, &Lstm)]) -> Pool {
    Pool::generate(model, derive_seed(config.seed, SeedPurpose::Eval, 0), frozen, 0, config.eval_samples)
}

/// One candidate of the paper's round: its checkpoint when there is one, else trained for `N` iterations from
/// its starting network, scored and checkpointed. (`imas2 plan --executor slurm` runs this in a task per
/// candidate.)
pub(crate) fn train_candidate(context: &RoundContext<'_>, c: u32) -> Result<CandidateResult> {
    let (model, train, progress) = (context.model, context.config.train, context.progress);
    if let Some(done) = context.read_checkpoint(c)? {
        progress.advance(train.iterations as u64);
        return Ok(done);
    }
    let sensor = model.sensor_index(c).expect("checked");
    let start = context.starting_network(sensor)?;
    let keep = train.imitate_myopic > 0 && train.keep_warm_start;
    // The start is only needed again when it may be kept.
    let kept_start = keep.then(|| start.clone());
    let mut trained = train_from(model, context.train_episodes(), sensor, &train, start, &|| progress.advance(1));
    let mut e = Evaluation::from_outcomes(model, train.objective, &context.score(sensor, &trained.lstm));
    // Asked for: the policy gradient must not lose what the warm start knew; keep the better of the two.
    let mut kept_warm_start = false;
    if let Some(start) = kept_start {
        let before = Evaluation::from_outcomes(model, train.objective, &context.score(sensor, &start));
        if before.entropy_bits < e.entropy_bits {
            (trained.lstm, e, kept_warm_start) = (start, before, true);
        }
    }
    let score = CandidateScore {
        sensor: c,
        entropy_bits: e.entropy_bits,
        std_error: e.std_error,
        accuracy: e.accuracy,
        final_training_entropy_bits: trained.final_training_entropy_bits(),
        ms_per_iteration: trained.ms_per_iteration,
        kept_warm_start,
        iterations: None,
        cuts: Vec::new(),
        dropped: None,
    };
    context.write_checkpoint(&score, &trained.curve, &trained.lstm)?;
    Ok((score, trained.curve, trained.lstm))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::lstm::{LstmShape, TokenMap};
    use crate::selection::config::Schedule;
    use crate::training::config::{Estimator, TrainConfig};
    use shared::scenario::builtin;
    use shared::world::{stream, Objective};

    /// The shortlist keeps the `keep` best by their screening score and lists every candidate best
    /// first; a score is the myopic policy's beside the frozen network on the round's episodes: within
    /// four standard errors of the per-episode myopic policy beside the same network in the world loop,
    /// on other episodes (without the frozen sensor's records it would be far off).
    #[test]
    fn a_shortlist_keeps_the_candidates_whose_myopic_policy_scores_best_beside_the_frozen_ones() {
        use crate::training::lstm::FrozenLstm;
        use crate::policy::team::{Participant, PolicyTeam};
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let frozen = Lstm::init(LstmShape { tokens: TokenMap::of(&model, 2), embedding: 8, hidden: 8 }, &mut stream(1, 2, 0));
        let episodes = 1500;
        let pool = Pool::generate(&model, 5, &[(2, &frozen)], 0, episodes);
        let remaining: Vec<u32> = [8usize, 0, 4, 7].iter().map(|&s| model.sensors()[s].id).collect();
        let (kept, scores) = shortlist(&model, Objective::Type, &pool, &remaining, 2);
        assert_eq!(scores.iter().map(|s| s.sensor).collect::<std::collections::BTreeSet<u32>>(), remaining.iter().copied().collect());
        assert!(scores.windows(2).all(|w| w[0].myopic_entropy_bits <= w[1].myopic_entropy_bits), "best first");
        assert_eq!(scores.iter().map(|s| s.shortlisted).collect::<Vec<bool>>(), [true, true, false, false]);
        let expected: Vec<u32> = remaining.iter().copied().filter(|id| scores[..2].iter().any(|s| s.sensor == *id)).collect();
        assert_eq!(kept, expected, "the kept candidates in the given order");
        let beside = FrozenLstm::new(frozen.clone());
        let mut world = shared::world::World::new(&model, Objective::Type);
        for score in &scores {
            let sensor = model.sensor_index(score.sensor).unwrap();
            let myopic = crate::policy::myopic::Myopic::new(&model, sensor);
            let participants = [Participant { sensor: 2, policy: &beside }, Participant { sensor, policy: &myopic }];
            let mut team = PolicyTeam::new(&participants);
            let outcomes: Vec<Outcome> = (0..episodes as u64).map(|e| world.run(&mut team, 77, e, |_, _| ()).unwrap()).collect();
            let reference = Evaluation::from_outcomes(&model, Objective::Type, &outcomes);
            let se = reference.std_error.hypot(score.std_error);
            assert!((reference.entropy_bits - score.myopic_entropy_bits).abs() < 4.0 * se, "sensor {}: screened {} against {} ± {se}", score.sensor, score.myopic_entropy_bits, reference.entropy_bits);
        }
    }

    /// The team teacher imitates on the round's training episodes, so they are as many as its
    /// imitation takes; the policy gradient's episodes are the same as without it.
    #[test]
    fn the_training_episodes_hold_the_team_teachers_imitation() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let train = |teacher| TrainConfig { iterations: 3, samples: 4, learning_rate: 1e-3, estimator: Estimator::Stepwise, objective: Objective::Type, embedding: 8, hidden: 8, backend: Default::default(), imitate_myopic: 10, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher };
        let config = |teacher| PlanConfig { candidates: vec![2, 4], k: 2, train: train(teacher), eval_samples: 10, seed: 3, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None };
        let frozen = Lstm::init(LstmShape { tokens: TokenMap::of(&model, 2), embedding: 8, hidden: 8 }, &mut stream(1, 2, 0));
        let beside = [(2, &frozen)];
        let (team, myopic) = (train_episodes(&model, &config(Teacher::Team), 2, &beside), train_episodes(&model, &config(Teacher::Myopic), 2, &beside));
        assert_eq!((team.len(), myopic.len()), (40, 12));
        assert_eq!(train_episodes(&model, &config(Teacher::Team), 1, &[]).len(), 12, "alone the team teacher is the myopic one");
        let (team, myopic) = (team.whole().unwrap(), myopic.whole().unwrap());
        for e in 0..myopic.len() {
            for t in 0..model.horizon() {
                assert_eq!((team.state(e, t), team.record(e, t)), (myopic.state(e, t), myopic.record(e, t)));
            }
        }
    }
}
