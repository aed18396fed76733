//! Monte-Carlo estimation of the perception objective and of MAP accuracy.
//!
//! `H(Z | Y) = E_y[H(Z | y)]`: each sampled episode's observations go through
//! the exact forward filter, which gives `H(Z | y)` (or `H(X_e | y)`) exactly
//! but for the states of negligible mass it drops (to far within 1e-12, see
//! `shared::filter`); only the outer expectation is Monte Carlo. Episodes are evaluated in
//! parallel, up to [`LANES`] of them per pass of the batched filter
//! ([`World::run_batch`], the same numbers as one episode at a time), and
//! reduced in episode order, so the result is bit-identical for any number
//! of threads.
//!
//! Beside the Monte-Carlo estimate: its exact counterpart for tiny scenarios ([`exact`]) and empirical
//! checks of the set function's properties ([`analysis`]). Not for training's own batch estimates
//! (`crate::training`), which score pools of episodes.

pub mod analysis;
pub mod exact;

use rayon::prelude::*;
use shared::batch_filter::{BatchFilter, LANES};
use shared::filter::FilterError;
use shared::model::Model;
use shared::world::{Evaluation, Objective, Outcome, Team, World};

use crate::progress::{Progress, Quiet};
use crate::policy::team::{Participant, PolicyTeam};

/// Runs episodes `0..samples` of `seed` with `participants` and scores each, in parallel, in order.
pub fn outcomes(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>, FilterError> {
    outcomes_reporting(model, participants, objective, samples, seed, "", &Quiet)
}

/// [`outcomes`] as one phase of `progress` (`samples` units, one per episode), labelled "`label`:
/// `samples` episodes" (without the label and colon when `label` is empty).
#[allow(clippy::too_many_arguments)]
pub fn outcomes_reporting(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64, label: &str, progress: &dyn Progress) -> Result<Vec<Outcome>, FilterError> {
    let episodes = format!("{samples} episodes");
    progress.start(samples as u64, &if label.is_empty() { episodes } else { format!("{label}: {episodes}") });
    let outcomes = team_outcomes(model, objective, || PolicyTeam::new(participants), samples, seed, progress);
    progress.finish();
    outcomes
}

/// Episodes `0..samples` of `seed` played by teams from `team` (one per worker) and scored, in parallel,
/// up to [`LANES`] episodes per pass of the batched filter, in episode order; `progress` advances by one
/// per episode.
pub fn team_outcomes<T: Team + Send>(model: &Model, objective: Objective, team: impl Fn() -> T + Sync + Send, samples: usize, seed: u64, progress: &dyn Progress) -> Result<Vec<Outcome>, T::Error>
where
    T::Error: Send,
{
    let passes: Vec<Result<Vec<Outcome>, T::Error>> = (0..samples.div_ceil(LANES))
        .into_par_iter()
        .map_init(
            || (World::new(model, objective), team(), BatchFilter::new(model, LANES)),
            |(world, team, filter), c| {
                let episodes = (c * LANES) as u64..((c + 1) * LANES).min(samples) as u64;
                let count = episodes.end - episodes.start;
                let o = world.run_batch(team, seed, episodes, filter);
                progress.advance(count);
                o
            },
        )
        .collect();
    let mut outcomes = Vec::with_capacity(samples);
    for pass in passes {
        outcomes.extend(pass?);
    }
    Ok(outcomes)
}

/// Estimates the objective of `participants` on `samples` episodes of `seed`.
pub fn evaluate(model: &Model, participants: &[Participant<'_>], objective: Objective, samples: usize, seed: u64) -> Result<Evaluation, FilterError> {
    let o = outcomes(model, participants, objective, samples, seed)?;
    Ok(Evaluation::from_outcomes(model, objective, &o))
}
