//! Where a round's candidates train: the [`Executor`] trait the schedules ask, in this process
//! ([`Local`]) or as Slurm job arrays ([`slurm`]).
//!
//! A key design decision is that the executor sits below the schedules: a schedule
//! (`crate::selection::round`'s full round, `crate::selection::halving`'s race) decides what to train and
//! what to keep, and asks its executor only to train a round's candidates, or a race's candidates to its
//! next cut, and to hand back their results. The executors train with the same functions from the same
//! inputs, and training does not depend on the thread count, so a plan does not depend on its executor.
//! A new executor is one module here implementing [`Executor`], and the option that picks it.
//!
//! Not for what is trained or in which order (`crate::selection`).

use anyhow::Result;
use rayon::prelude::*;
use shared::world::Outcome;

use crate::selection::config::PlanConfig;
use crate::selection::round::{train_candidate, CandidateResult, RoundContext};
use crate::selection::slice::Racer;
use crate::training::lstm::Lstm;

pub mod slurm;

/// What a halving race's slices need besides its racers.
pub struct Race<'a> {
    /// The round's candidates, in its order.
    pub remaining: &'a [u32],
    /// The networks candidates start from where they have one (`halving-warm`).
    pub warm: &'a [(u32, Lstm)],
    /// The sensors selected before the round, with their policies.
    pub selected: &'a [(u32, Lstm)],
    /// The race's cut points ([`crate::selection::slice::cuts`]).
    pub cuts: &'a [usize],
}

/// Trains a round's candidates where it runs.
pub trait Executor: Sync {
    /// Refuses, before anything is trained, a plan this executor cannot run.
    fn check(&self, config: &PlanConfig) -> Result<()>;

    /// Whether candidates train in this process: only then does a round sample its training episodes
    /// here, do racers hold their trainers, and can a race skip candidates lazily.
    fn trains_here(&self) -> bool;

    /// The paper's round: every candidate of `remaining` trained for `N` iterations (or read from its
    /// checkpoint), checkpointed, and scored; the results in `remaining`'s order. `selected` are the
    /// sensors chosen before the round, with their policies.
    fn full_round(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)]) -> Result<Vec<CandidateResult>>;

    /// `racers` trained on to cut `cut` of `race`, and their outcomes on the round's evaluation
    /// episodes there, in order; the context's progress advanced by the iterations trained.
    fn race_to(&self, context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<Vec<Vec<Outcome>>>;

    /// Fresh `racers` brought to cut `cut`, which an interrupted run already decided (the same training
    /// again), counting no progress.
    fn catch_up(&self, context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<()>;
}

/// In this process, in parallel over candidates.
#[derive(Clone, Copy, Debug, Default)]
pub struct Local;

impl Executor for Local {
    fn check(&self, _config: &PlanConfig) -> Result<()> {
        Ok(())
    }

    fn trains_here(&self) -> bool {
        true
    }

    fn full_round(&self, context: &RoundContext<'_>, remaining: &[u32], _selected: &[(u32, Lstm)]) -> Result<Vec<CandidateResult>> {
        remaining.par_iter().map(|&c| train_candidate(context, c)).collect()
    }

    fn race_to(&self, context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<Vec<Vec<Outcome>>> {
        let (target, progress) = (race.cuts[cut], context.progress);
        racers.par_iter_mut().for_each(|r| r.train_to(target, &|| progress.advance(1)));
        Ok(racers.par_iter_mut().map(|r| r.score(context, target)).collect())
    }

    fn catch_up(&self, _context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<()> {
        racers.par_iter_mut().for_each(|r| r.train_to(race.cuts[cut], &|| ()));
        Ok(())
    }
}
