//! The halving schedules of a greedy round (`imas2 plan --schedule
//! halving|halving-warm`): successive halving over the round's candidates.
//!
//! A round of `n` candidates with a budget of `N` iterations has
//! `R = ⌈log₂ n⌉` cuts before its end, at `⌈N / 2^R⌉, ⌈N / 2^(R−1)⌉, …,
//! ⌈N / 2⌉` iterations (the slice doubles from cut to cut; repeated values
//! are merged), and ends at `N`. Every candidate still in the race trains to
//! the next cut, then all are scored on the round's evaluation episodes (the
//! same episodes for all, so differences are paired). A candidate stays in
//! the race when
//! - it is not clearly worse than the leader (the lowest objective): its
//!   paired difference to the leader is at most two standard errors, and
//! - it is among the best `⌈a / 2⌉` of the `a` candidates at the cut (ties:
//!   the lower sensor id), which bounds a round's cost by
//!   `Σ_j a_j · (c_j − c_{j−1})` with `a_{j+1} = ⌈a_j / 2⌉` — about `(R + 2) / 2R`
//!   of the full schedule's `n · N`, less where the confidence test drops more.
//!
//! The last candidate standing trains to `N`, so the winner has had the full
//! budget of the round; a candidate that left the race is never chosen (its
//! score is that of a shorter training). Cuts with one candidate left are not
//! scored.
//!
//! A key design decision is that a candidate's training is not restarted at a
//! cut but continued: the trainer (its network and its optimiser's state)
//! lives across the cuts, and iteration `i` uses the round's training episodes
//! `i·M … (i+1)·M − 1` as under the full schedule, so a finalist's training is
//! exactly the one the full schedule would give it from the same start.
//!
//! **Starts.** Under `halving` a candidate starts every round from the same
//! network as under `full`, so a round whose race picks the candidate the full
//! schedule would pick gives byte-identical weights, and the two schedules
//! differ only where the race chose otherwise. Under `halving-warm`, from
//! round 2 on, a candidate starts from its own network at the end of the
//! previous round (trained beside one sensor fewer, for as long as it stayed
//! in that race).
//!
//! **Lazy skipping** (`imas2 plan --lazy MARGIN`, off by default). From
//! round 2 on, a candidate's gain when it was last scored — the objective
//! before that round minus its score at that race's first cut — bounds its
//! gain now if gains only shrink as sensors are added (submodularity). The
//! candidates are trained to the first cut in chunks of [`LAZY_CHUNK`],
//! those without a bound first, then by bound, highest first; before each
//! chunk, every candidate whose bound is below the best gain confirmed at the
//! cut so far (the objective before this round minus the candidate's score)
//! by more than `MARGIN` bits is skipped, with all after it. The race goes on
//! among those trained. This is a heuristic: the type objective is only
//! approximately submodular, a bound comes from other episodes' frozen
//! sensors, and when the round has fewer candidates than a power of two the
//! first cut comes later than the bound's, so the leader has trained longer.
//! The chunks do not depend on the number of threads, so neither does the
//! plan. The skipped candidates are written to
//! `checkpoints/round-<i>/skipped.json` before the race goes on, and appear in
//! plan.json's round as `skipped`, each with its bound and the leader's gain.
//! It runs on the local executor only.
//!
//! **Checkpoints.** A candidate's checkpoint is written when it leaves the
//! race or finishes it; the decision of every cut is written to
//! `checkpoints/round-<i>/cut-<j>.json` after the checkpoints of the
//! candidates it drops. `--resume` in the middle of a round reads the
//! decisions taken, retrains the remaining candidates to the last decided cut
//! (deterministically, so identically: the optimiser's state is not saved),
//! and goes on.


use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::world::{Estimate, Outcome, CLEAR_STD_ERRORS};

use crate::execution::{Executor, Race};
use crate::selection::report::{CutScore, GainBound, SkippedCandidate};
use crate::selection::round::{CandidateResult, RoundContext};
use crate::selection::slice::{cuts, Racer};
use crate::training::lstm::Lstm;
use crate::training::train::CandidateTrainer;

/// Candidates trained to the first cut together under lazy skipping, before the bounds are checked again:
/// a fixed number, so that the plan does not depend on the threads.
pub const LAZY_CHUNK: usize = 4;

/// What lazy skipping needs of the plan (see the module's documentation).
pub(crate) struct Lazy<'a> {
    /// The objective before this round: the last winner's score, or the prior, bits.
    pub base_bits: f64,
    /// How far below the best confirmed gain a bound must be for its candidate to be skipped, bits.
    pub margin_bits: f64,
    /// Each candidate's gain when it was last scored.
    pub bounds: &'a std::collections::BTreeMap<u32, GainBound>,
}

/// Lazy skipping's decision, as written to `checkpoints/round-<i>/skipped.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct SkipRecord {
    round: usize,
    /// The round's candidates, in its order.
    remaining: Vec<u32>,
    skipped: Vec<SkippedCandidate>,
    /// CRC-32 of the JSON of the fields above.
    checksum: u32,
}

impl SkipRecord {
    /// The decision written at `path`, refused unless it is round `round`'s among `remaining` and checks.
    fn read(path: &std::path::Path, round: usize, remaining: &[u32]) -> Result<Vec<SkippedCandidate>> {
        let refuse = |why: &str| anyhow::anyhow!("{}: {why}; delete it and the round's cut files to run the round's race again", path.display());
        let record: SkipRecord = serde_json::from_slice(&std::fs::read(path)?).map_err(|e| refuse(&e.to_string()))?;
        if record.sum()? != record.checksum {
            return Err(refuse("its checksum does not match its contents"));
        }
        if record.round != round || record.remaining != remaining {
            return Err(refuse(&format!("it is not the decision of round {round} among {remaining:?}")));
        }
        Ok(record.skipped)
    }

    fn sum(&self) -> Result<u32> {
        let unsummed = serde_json::json!([self.round, self.remaining, self.skipped]);
        Ok(shared::blob::CRC.checksum(&serde_json::to_vec(&unsummed)?))
    }
}

/// What [`CutRecord::replay`] finds: the candidates still in the race, the scores of the decided
/// cuts (candidate, score), and the first cut not decided.
type Replayed = (Vec<u32>, Vec<(u32, CutScore)>, usize);

/// A cut's decision, as written to `checkpoints/round-<i>/cut-<j>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct CutRecord {
    round: usize,
    cut: usize,
    iteration: usize,
    /// The candidates in the race at the cut, in the round's order.
    alive: Vec<u32>,
    /// Their scores, in the same order.
    scores: Vec<CutScore>,
    /// Those that stay, in the round's order.
    survivors: Vec<u32>,
    /// CRC-32 of the JSON of the fields above.
    checksum: u32,
}

impl CutRecord {
    /// The cut decisions an interrupted race among `alive` wrote, in order: the candidates still in the
    /// race after them, every score they hold, and the first cut not decided.
    fn replay(context: &RoundContext<'_>, cuts: &[usize], mut alive: Vec<u32>) -> Result<Replayed> {
        let mut history: Vec<(u32, CutScore)> = Vec::new();
        let mut next_cut = 0;
        while next_cut + 1 < cuts.len() {
            let path = context.run.race_cut(context.round, next_cut);
            if !path.exists() {
                break;
            }
            let refuse = |why: &str| anyhow::anyhow!("{}: {why}; delete it and the round's later cut files to run the race on from the cut before", path.display());
            let record: CutRecord = serde_json::from_slice(&std::fs::read(&path)?).map_err(|e| refuse(&e.to_string()))?;
            if record.sum()? != record.checksum {
                return Err(refuse("its checksum does not match its contents"));
            }
            if record.round != context.round || record.cut != next_cut || record.iteration != cuts[next_cut] || record.alive != alive {
                return Err(refuse(&format!("it is not the decision of cut {next_cut} (iteration {}) among {alive:?} here", cuts[next_cut])));
            }
            history.extend(record.alive.iter().copied().zip(record.scores));
            alive = record.survivors;
            next_cut += 1;
        }
        Ok((alive, history, next_cut))
    }

    fn sum(&self) -> Result<u32> {
        let unsummed = serde_json::json!([self.round, self.cut, self.iteration, self.alive, self.scores, self.survivors]);
        Ok(shared::blob::CRC.checksum(&serde_json::to_vec(&unsummed)?))
    }
}

/// Runs round `context.round` as a halving race over `remaining`, each
/// candidate starting from its network in `warm` when it has one there, its
/// slices trained by `executor` (`selected`: the sensors chosen before the
/// round, with their policies); with `lazy`, from round 2 on, skipping the
/// candidates whose bound is too low. Returns the result of every candidate
/// trained, in `remaining`'s order (only finalists have `dropped == None`),
/// and those skipped.
///
/// # Panics
/// With `lazy` on an executor that does not train here (the plan refuses them together).
pub(crate) fn race(context: &RoundContext<'_>, executor: &dyn Executor, remaining: &[u32], warm: &[(u32, Lstm)], selected: &[(u32, Lstm)], lazy: Option<&Lazy<'_>>) -> Result<(Vec<CandidateResult>, Vec<SkippedCandidate>)> {
    assert!(executor.trains_here() || lazy.is_none(), "lazy skipping runs on the local executor only");
    let (config, progress) = (context.config, context.progress);
    let cuts = cuts(config.train.iterations, remaining.len());
    let race = Race { remaining, warm, selected, cuts: &cuts };
    let (run, round) = (context.run, context.round);
    let lazy = lazy.filter(|_| round > 1 && cuts.len() > 1);
    // Lazy skipping's decision, when an interrupted run took it.
    let skip_path = run.race_skipped(round);
    let decided = match lazy.is_some() && skip_path.exists() {
        true => Some(SkipRecord::read(&skip_path, round, remaining)?),
        false => None,
    };
    let skip_decided = decided.is_some();
    let mut skipped: Vec<SkippedCandidate> = decided.unwrap_or_default();
    let is_skipped = |c: u32| skipped.iter().any(|s| s.sensor == c);
    let mut finished: Vec<CandidateResult> = Vec::new();
    for &c in remaining {
        if let Some(done) = context.read_checkpoint(c)? {
            progress.advance(done.0.iterations.unwrap_or(config.train.iterations) as u64);
            finished.push(done);
        }
    }
    let in_order = |mut finished: Vec<CandidateResult>| -> Vec<CandidateResult> {
        finished.sort_by_key(|r| remaining.iter().position(|&c| c == r.0.sensor));
        finished
    };
    if finished.len() + skipped.len() == remaining.len() {
        return Ok((in_order(finished), skipped));
    }

    // The decisions an interrupted run took.
    let (mut alive, history, next_cut) = CutRecord::replay(context, &cuts, remaining.iter().copied().filter(|&c| !is_skipped(c)).collect())?;
    // A finalist's checkpoint is final; a checkpoint of a candidate dropped at a cut whose decision was not
    // written is taken again with that decision (deterministically, the same).
    alive.retain(|c| !finished.iter().any(|f| f.0.sensor == *c && f.0.dropped.is_none()));
    finished.retain(|f| f.0.dropped.is_none() || !alive.contains(&f.0.sensor));
    if alive.is_empty() {
        bail!("round {}: its cut files and checkpoints disagree; delete checkpoints/round-{} to run the round again", context.round, context.round);
    }

    let mut racers = start_racers(context, executor, &alive, warm, &history)?;
    // Back to the last decided cut: the same training again (or the slices Slurm tasks trained), not counted
    // as progress.
    if next_cut > 0 {
        executor.catch_up(context, &race, &mut racers, next_cut - 1)?;
    }

    if let (Some(lazy), false, 0) = (lazy, skip_decided, next_cut) {
        skipped = skip_lazily(context, lazy, &mut racers, cuts[0]);
        let mut record = SkipRecord { round, remaining: remaining.to_vec(), skipped: skipped.clone(), checksum: 0 };
        record.checksum = record.sum()?;
        shared::run::write_atomically(&skip_path, &serde_json::to_vec_pretty(&record)?)?;
    }

    run_cuts(context, executor, &race, racers, next_cut, &mut finished)?;
    for r in finished.iter().filter(|r| r.0.dropped.is_none() && !context.run.checkpoint(context.round, r.0.sensor).1.exists()) {
        context.write_checkpoint(&r.0, &r.1, &r.2)?;
    }
    Ok((in_order(finished), skipped))
}

/// The racers `alive`, each with the scores `history` holds of it; trained here, each with its trainer
/// from its network in `warm` or its starting network (made in parallel: a first start is its warm
/// start's imitation).
fn start_racers<'a>(context: &'a RoundContext<'_>, executor: &dyn Executor, alive: &[u32], warm: &[(u32, Lstm)], history: &[(u32, CutScore)]) -> Result<Vec<Racer<'a>>> {
    let (model, config) = (context.model, context.config);
    alive
        .par_iter()
        .map(|&id| {
            let sensor = model.sensor_index(id).expect("checked");
            let trainer = match executor.trains_here() {
                false => None,
                true => {
                    let start = match warm.iter().find(|w| w.0 == id) {
                        Some(w) => w.1.clone(),
                        None => context.starting_network(sensor)?,
                    };
                    Some(CandidateTrainer::from_network(model, context.train_episodes(), sensor, &config.train, start))
                }
            };
            let cuts = history.iter().filter(|h| h.0 == id).map(|h| h.1.clone()).collect();
            Ok(Racer { id, sensor, trainer, network: None, done: 0, curve: Vec::new(), times: Vec::new(), cuts, scored: None })
        })
        .collect()
}

/// The race from cut `next_cut` on: `racers` trained to each cut, the cut decided and written, those
/// dropped checkpointed; every candidate's result pushed to `finished` as it leaves or ends the race.
fn run_cuts(context: &RoundContext<'_>, executor: &dyn Executor, race: &Race<'_>, mut racers: Vec<Racer<'_>>, next_cut: usize, finished: &mut Vec<CandidateResult>) -> Result<()> {
    let (cuts, run, round) = (race.cuts, context.run, context.round);
    let mut j = next_cut;
    while j < cuts.len() {
        // Alone, a racer trains on to the end without being scored at the cuts between.
        if racers.len() == 1 {
            j = cuts.len() - 1;
        }
        let (target, last) = (cuts[j], j + 1 == cuts.len());
        let outcomes = executor.race_to(context, race, &mut racers, j)?;
        if last {
            finished.extend(racers.into_iter().zip(&outcomes).map(|(r, o)| r.result(context, o, None)));
            break;
        }
        let (scores, keep) = decide(&racers, &outcomes, target);
        let ids: Vec<u32> = racers.iter().map(|r| r.id).collect();
        let mut stay = Vec::new();
        for ((mut r, o), (score, why)) in racers.into_iter().zip(&outcomes).zip(scores.iter().cloned().zip(keep)) {
            r.cuts.push(score);
            match why {
                None => stay.push(r),
                Some(why) => {
                    let result = r.result(context, o, Some(why));
                    context.write_checkpoint(&result.0, &result.1, &result.2)?;
                    finished.push(result);
                }
            }
        }
        racers = stay;
        let survivors = racers.iter().map(|r| r.id).collect();
        let mut record = CutRecord { round, cut: j, iteration: target, alive: ids, scores, survivors, checksum: 0 };
        record.checksum = record.sum()?;
        shared::run::write_atomically(&run.race_cut(round, j), &serde_json::to_vec_pretty(&record)?)?;
        j += 1;
    }
    Ok(())
}

/// Trains `racers` to the first cut at `target` iterations in chunks of [`LAZY_CHUNK`], in the order of
/// their bounds, until every one left is skipped or trained; removes the skipped and returns them, in the
/// order they were skipped in.
fn skip_lazily(context: &RoundContext<'_>, lazy: &Lazy<'_>, racers: &mut Vec<Racer<'_>>, target: usize) -> Vec<SkippedCandidate> {
    let bound = |r: &Racer<'_>| lazy.bounds.get(&r.id).copied();
    // Unbounded first, then the highest bound first; a stable sort keeps the round's order on ties.
    let mut order: Vec<usize> = (0..racers.len()).collect();
    order.sort_by(|&a, &b| {
        let key = |r: &Racer<'_>| bound(r).map_or(f64::INFINITY, |b| b.gain_bits);
        key(&racers[b]).total_cmp(&key(&racers[a]))
    });
    // The best gain confirmed at the cut: (candidate, gain).
    let mut leader: Option<(u32, f64)> = None;
    let mut at = 0;
    while at < order.len() {
        let beaten = |i: usize| match (leader, bound(&racers[i])) {
            (Some((_, best)), Some(b)) => b.gain_bits < best - lazy.margin_bits,
            _ => false,
        };
        let chunk: Vec<usize> = order[at..].iter().copied().take(LAZY_CHUNK).take_while(|&i| !beaten(i)).collect();
        if chunk.is_empty() {
            break;
        }
        let progress = context.progress;
        racers.par_iter_mut().enumerate().filter(|(i, _)| chunk.contains(i)).for_each(|(_, r)| {
            r.train_to(target, &|| progress.advance(1));
            r.score(context, target);
        });
        for &i in &chunk {
            let outcomes = &racers[i].scored.as_ref().expect("scored just above").1;
            let gain = lazy.base_bits - Estimate::of(outcomes.iter().map(|o| o.entropy_bits)).mean;
            if leader.is_none_or(|(_, best)| gain > best) {
                leader = Some((racers[i].id, gain));
            }
        }
        at += chunk.len();
    }
    let skip: Vec<usize> = order[at..].to_vec();
    let (leader, leader_gain_bits) = leader.expect("the first chunk is never skipped");
    let skipped = skip
        .iter()
        .map(|&i| SkippedCandidate { sensor: racers[i].id, bound: bound(&racers[i]).expect("only bounded candidates are skipped"), leader, leader_gain_bits, leader_iteration: target })
        .collect();
    let mut i = 0;
    racers.retain(|_| {
        i += 1;
        !skip.contains(&(i - 1))
    });
    skipped
}

/// Every racer's score at the cut at `iteration`, and for each `None` if it
/// stays or why it leaves.
fn decide(racers: &[Racer<'_>], outcomes: &[Vec<Outcome>], iteration: usize) -> (Vec<CutScore>, Vec<Option<String>>) {
    let entropies: Vec<Vec<f64>> = outcomes.iter().map(|o| Outcome::entropies(o)).collect();
    let means: Vec<Estimate> = entropies.iter().map(|h| Estimate::of(h.iter().copied())).collect();
    let mut order: Vec<usize> = (0..racers.len()).collect();
    order.sort_by(|&a, &b| means[a].mean.total_cmp(&means[b].mean).then(racers[a].id.cmp(&racers[b].id)));
    let leader = order[0];
    let keep = racers.len().div_ceil(2);
    let scores: Vec<CutScore> = (0..racers.len())
        .map(|i| {
            let d = Estimate::paired_difference(&entropies[i], &entropies[leader]);
            CutScore {
                iteration,
                entropy_bits: means[i].mean,
                std_error: means[i].std_error,
                leader: racers[leader].id,
                minus_leader_bits: d.mean,
                minus_leader_std_error: d.std_error,
            }
        })
        .collect();
    let why = (0..racers.len())
        .map(|i| {
            let s = &scores[i];
            let rank = order.iter().position(|&o| o == i).expect("every racer is ranked");
            let behind = format!("{:+.4} ± {:.4} bits behind sensor {}", s.minus_leader_bits, s.minus_leader_std_error, s.leader);
            if i != leader && s.minus_leader_bits > CLEAR_STD_ERRORS * s.minus_leader_std_error {
                Some(format!("clearly worse at iteration {iteration}: {behind} (over {CLEAR_STD_ERRORS} standard errors)"))
            } else if rank >= keep {
                Some(format!("not among the best {keep} of {} at iteration {iteration}: {behind}", racers.len()))
            } else {
                None
            }
        })
        .collect();
    (scores, why)
}
