//! One candidate of a halving race: the cut points of a race ([`cuts`]), the [`Racer`] that trains a
//! candidate from cut to cut in this process, and what a slice trained in a process of its own hands
//! back ([`SliceResult`], `train_slice`).
//!
//! Not for the race's decisions (`crate::selection::halving`) nor for where slices train
//! (`crate::execution`).

use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use shared::run::RunDir;
use shared::world::{Evaluation, Outcome};

use crate::selection::report::{CandidateScore, CutScore};
use crate::selection::round::{CandidateResult, RoundContext};
use crate::training::adam::AdamState;
use crate::training::lstm::Lstm;
use crate::training::train::{median, CandidateTrainer, Trained};
use crate::training::weights::{self, WeightsInfo};

/// The iterations at which a race of `candidates` with a budget of
/// `iterations` is cut, ascending; the last is `iterations`.
pub fn cuts(iterations: usize, candidates: usize) -> Vec<usize> {
    let r = candidates.max(1).next_power_of_two().trailing_zeros();
    let mut cuts: Vec<usize> = (0..=r).map(|j| iterations.div_ceil(1 << (r - j)).max(1)).collect();
    cuts.dedup();
    cuts
}

/// The most iterations a race of `candidates` can train: every cut keeping
/// the best half.
pub fn iterations_bound(iterations: usize, candidates: usize) -> usize {
    let (mut alive, mut done, mut total) = (candidates, 0, 0);
    for c in cuts(iterations, candidates) {
        total += alive * (c - done);
        done = c;
        alive = alive.div_ceil(2);
    }
    total
}

/// One candidate in the race.
pub struct Racer<'a> {
    /// Sensor id.
    pub id: u32,
    /// Model position.
    pub sensor: usize,
    /// Its training, in this process; `None` when Slurm tasks train it, slice by slice.
    pub trainer: Option<CandidateTrainer<'a>>,
    /// Its network after the last slice a Slurm task trained.
    pub network: Option<Lstm>,
    /// Iterations trained.
    pub done: usize,
    /// Training estimate of every iteration, bits.
    pub curve: Vec<f64>,
    /// Wall time of every iteration, ms.
    pub times: Vec<f64>,
    /// Its scores at the cuts passed.
    pub cuts: Vec<CutScore>,
    /// Its scores on the round's evaluation episodes after the iterations given, when taken before its cut.
    pub scored: Option<(usize, Vec<Outcome>)>,
}

impl Racer<'_> {
    /// Trains to `target` iterations, calling `progress` after each.
    ///
    /// # Panics
    /// If it is trained by Slurm tasks.
    pub(crate) fn train_to(&mut self, target: usize, progress: &(dyn Fn() + Sync)) {
        let trainer = self.trainer.as_mut().expect("trained in this process");
        while self.done < target {
            let started = Instant::now();
            self.curve.push(trainer.iteration(self.done));
            self.times.push(started.elapsed().as_secs_f64() * 1e3);
            self.done += 1;
            progress();
        }
        // Every racer of a round waits between slices; only those training hold a batch filter's beliefs.
        trainer.release_buffers();
    }

    /// Its scores on the round's evaluation episodes after `target` iterations (it has had them), taken once.
    pub(crate) fn score(&mut self, context: &RoundContext<'_>, target: usize) -> Vec<Outcome> {
        debug_assert_eq!(self.done, target, "trained to the cut");
        match &self.scored {
            Some((at, outcomes)) if *at == target => outcomes.clone(),
            _ => {
                let outcomes = context.score(self.sensor, &self.network());
                self.scored = Some((target, outcomes.clone()));
                outcomes
            }
        }
    }

    /// Its network as trained so far.
    pub(crate) fn network(&self) -> Lstm {
        match &self.trainer {
            Some(t) => t.network(),
            None => self.network.clone().expect("a slice was taken"),
        }
    }

    /// Takes the result of a slice a Slurm task trained; returns its scores at the cut.
    pub(crate) fn take_slice(&mut self, slice: SliceResult) -> Result<Vec<Outcome>> {
        self.network = Some(slice.lstm()?);
        self.curve.extend(slice.curve);
        self.times.extend(slice.times);
        self.done = slice.iteration;
        Ok(slice.outcomes)
    }

    /// Its result, scored by `outcomes` (on the round's evaluation episodes).
    pub(crate) fn result(mut self, context: &RoundContext<'_>, outcomes: &[Outcome], dropped: Option<String>) -> CandidateResult {
        let e = Evaluation::from_outcomes(context.model, context.config.train.objective, outcomes);
        let trained = Trained { lstm: self.network(), curve: self.curve, ms_per_iteration: median(&mut self.times) };
        let score = CandidateScore {
            sensor: self.id,
            entropy_bits: e.entropy_bits,
            std_error: e.std_error,
            accuracy: e.accuracy,
            final_training_entropy_bits: trained.final_training_entropy_bits(),
            ms_per_iteration: trained.ms_per_iteration,
            kept_warm_start: false,
            iterations: Some(self.done),
            cuts: self.cuts,
            dropped,
        };
        (score, trained.curve, trained.lstm)
    }
}

/// What the task that trained a candidate to one cut of a halving race hands back: enough to score it at the
/// cut and for the next slice to go on exactly as one process would.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SliceResult {
    /// 1-based round.
    pub round: usize,
    /// The cut trained to.
    pub cut: usize,
    /// Sensor id.
    pub sensor: u32,
    /// Iterations trained in all, `cuts[cut]`.
    pub iteration: usize,
    /// This slice's training estimates, one per iteration.
    pub curve: Vec<f64>,
    /// This slice's wall time per iteration, ms.
    pub times: Vec<f64>,
    /// The candidate's outcomes on the round's evaluation episodes at the cut.
    pub outcomes: Vec<Outcome>,
    /// The network at the cut, as a weights file.
    pub network: Vec<u8>,
    /// Adam's state at the cut, for the next slice.
    pub optimiser: AdamState,
}

impl SliceResult {
    pub(crate) fn to_bytes(&self) -> Vec<u8> {
        shared::run::to_checked_postcard(self)
    }

    /// The slice result of `sensor` at `cut` of `round` in `run`, refused when it is damaged or another's.
    pub(crate) fn read(run: &RunDir, round: usize, sensor: u32, cut: usize, iteration: usize) -> Result<SliceResult> {
        let path = run.slurm_slice(round, sensor, cut);
        let refuse = |why: String| anyhow!("{}: {why}; delete it to train that slice again", path.display());
        let slice: SliceResult = shared::run::from_checked_postcard(&shared::run::read(&path, Some("written by imas2 plan-task"))?).map_err(refuse)?;
        if (slice.round, slice.sensor, slice.cut, slice.iteration) != (round, sensor, cut, iteration) {
            return Err(refuse(format!("it is sensor {}'s slice to iteration {} at cut {} of round {}", slice.sensor, slice.iteration, slice.cut, slice.round)));
        }
        Ok(slice)
    }

    /// Its network.
    pub(crate) fn lstm(&self) -> Result<Lstm> {
        Ok(weights::from_bytes(&self.network)?.0)
    }
}

/// Trains candidate `id` of the halving race over `remaining` in the round of `context` to cut `cut`, in a
/// process of its own (a Slurm task): from its slice result at the latest earlier cut that has one, with
/// the optimiser's state, else from `warm` or its starting network; then scores it on the round's
/// evaluation episodes.
pub(crate) fn train_slice(context: &RoundContext<'_>, remaining: &[u32], id: u32, cut: usize, warm: Option<Lstm>) -> Result<SliceResult> {
    let (model, config, run, round) = (context.model, context.config, context.run, context.round);
    let cuts = cuts(config.train.iterations, remaining.len());
    if cut >= cuts.len() {
        bail!("--cut {cut}: a race of {} candidates over {} iterations has cuts 0 to {}", remaining.len(), config.train.iterations, cuts.len() - 1);
    }
    let sensor = model.sensor_index(id).with_context(|| format!("the scenario has no sensor {id}"))?;
    let (start, done, optimiser) = match (0..cut).rev().find(|&j| run.slurm_slice(round, id, j).exists()) {
        Some(j) => {
            let slice = SliceResult::read(run, round, id, j, cuts[j])?;
            (slice.lstm()?, cuts[j], Some(slice.optimiser))
        }
        None => (warm.map_or_else(|| context.starting_network(sensor), Ok)?, 0, None),
    };
    let mut trainer = CandidateTrainer::from_network(model, context.train_episodes(), sensor, &config.train, start);
    if let Some(state) = optimiser {
        trainer.restore_optimiser(state).map_err(|e| anyhow::anyhow!("sensor {id}'s slice before cut {cut}: {e}"))?;
    }
    let mut racer = Racer { id, sensor, trainer: Some(trainer), network: None, done, curve: Vec::new(), times: Vec::new(), cuts: Vec::new(), scored: None };
    racer.train_to(cuts[cut], &|| ());
    let trainer = racer.trainer.as_ref().expect("trained here");
    let network = trainer.network();
    let optimiser = trainer.optimiser_state().context("the training backend cannot hand its optimiser state from one slice to the next: run a halving schedule on Slurm with --backend native")?;
    let info = WeightsInfo { sensor: id, scenario_fingerprint: model.fingerprint(), shape: network.shape() };
    Ok(SliceResult { round, cut, sensor: id, iteration: cuts[cut], curve: racer.curve, times: racer.times, outcomes: context.score(sensor, &network), network: weights::to_bytes(&network, &info)?, optimiser })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cut_points_double_and_end_at_the_budget() {
        assert_eq!(cuts(1000, 9), vec![63, 125, 250, 500, 1000]);
        assert_eq!(cuts(1000, 8), vec![125, 250, 500, 1000]);
        assert_eq!(cuts(1000, 5), vec![125, 250, 500, 1000]);
        assert_eq!(cuts(1000, 2), vec![500, 1000]);
        assert_eq!(cuts(1000, 1), vec![1000]);
        assert_eq!(cuts(3, 9), vec![1, 2, 3]);
        // 9 candidates: 9·63 + 5·62 + 3·125 + 2·250 + 1·500.
        assert_eq!(iterations_bound(1000, 9), 567 + 310 + 375 + 500 + 500);
        assert_eq!(iterations_bound(1000, 1), 1000);
        let full: usize = (5..=9).map(|n| n * 1000).sum();
        let halving: usize = (5..=9).map(|n| iterations_bound(1000, n)).sum();
        assert!(halving * 100 <= full * 35, "{halving} of {full}");
    }
}
