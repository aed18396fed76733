//! Monte-Carlo estimation of the perception objective and of MAP accuracy.
//!
//! `H(Z | Y) = E_y[H(Z | y)]`: each sampled episode's observations go through
//! the exact forward filter, which gives `H(Z | y)` (or `H(X_e | y)`) exactly;
//! only the outer expectation is Monte Carlo. Episodes are evaluated in
//! parallel and reduced in episode order, so the result is bit-identical for
//! any number of threads.

use rayon::prelude::*;
use shared::filter::FilterError;
use shared::model::Model;
use shared::world::{Evaluation, Objective, Outcome, World};

use crate::progress::{Progress, Quiet};
use crate::team::{Participant, PolicyTeam};

/// Runs episodes `0..samples` of `seed` with `participants` and scores each, in parallel, in order.
pub fn outcomes(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>, FilterError> {
    outcomes_reporting(model, participants, objective, samples, seed, &Quiet)
}

/// [`outcomes`], advancing `progress` by one per episode (one phase of `samples` units).
pub fn outcomes_reporting(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64, progress: &dyn Progress) -> Result<Vec<Outcome>, FilterError> {
    progress.start(samples as u64, &format!("{samples} episodes"));
    let outcomes = (0..samples as u64)
        .into_par_iter()
        .map_init(
            || (World::new(model, objective), PolicyTeam::new(participants)),
            |(world, team), i| {
                let o = world.run(team, seed, i, |_, _| ());
                progress.advance(1);
                o
            },
        )
        .collect();
    progress.finish();
    outcomes
}

/// Estimates the objective of `participants` on `samples` episodes of `seed`.
pub fn evaluate(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64) -> Result<Evaluation, FilterError> {
    let o = outcomes(model, participants, objective, samples, seed)?;
    Ok(Evaluation::from_outcomes(model, objective, &o))
}
