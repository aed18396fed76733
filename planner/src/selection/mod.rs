//! Choosing the sensors: IMAS²'s greedy rounds ([`plan`]), what every candidate of a round shares and
//! the paper's full round ([`round`]), the halving schedules ([`halving`]), block-coordinate refinement
//! after the rounds ([`refine`]), sharpening the selected policies ([`sharpen`]), and the selection baselines (independent policy gradient, set
//! selectors, brute force: [`baseline`]).
//!
//! A key design decision is that the schedules meet in one place, `run_round`: the plan asks it for a
//! round's results and does not know which schedule made them, so a new schedule is its module, its
//! variant of [`config::Schedule`] and its arms here.
//!
//! Not for how a candidate is trained (`crate::training`) nor where (`crate::execution`).

pub mod baseline;
pub mod halving;
pub mod config;
pub mod plan;
pub mod report;
pub mod refine;
pub mod round;
pub mod sharpen;
pub mod slice;

use anyhow::Result;

use crate::execution::Executor;
use crate::selection::config::{PlanConfig, Schedule};
use crate::selection::halving::Lazy;
use crate::selection::report::SkippedCandidate;
use crate::selection::round::{CandidateResult, RoundContext};
use crate::training::lstm::Lstm;

/// The round of `context` under the plan's schedule, its candidates `remaining` trained by `executor`
/// beside `selected` (`last_round`: every candidate's network at the end of the previous round; `lazy`:
/// lazy skipping's bounds, for the races): every candidate's result in `remaining`'s order, and those
/// skipped.
pub(crate) fn run_round(context: &RoundContext<'_>, executor: &dyn Executor, remaining: &[u32], selected: &[(u32, Lstm)], last_round: &[(u32, Lstm)], lazy: Option<&Lazy<'_>>) -> Result<(Vec<CandidateResult>, Vec<SkippedCandidate>)> {
    match context.config.schedule {
        Schedule::Full => Ok((executor.full_round(context, remaining, selected)?, Vec::new())),
        Schedule::Halving => halving::race(context, executor, remaining, &[], selected, lazy),
        Schedule::HalvingWarm => halving::race(context, executor, remaining, last_round, selected, lazy),
    }
}

/// The most policy-gradient iterations a round of `candidates` can train under `config`'s schedule.
pub(crate) fn round_iterations_bound(config: &PlanConfig, candidates: usize) -> u64 {
    let candidates = config.shortlist.map_or(candidates, |keep| candidates.min(keep));
    match config.schedule {
        Schedule::Full => (candidates * config.train.iterations) as u64,
        Schedule::Halving | Schedule::HalvingWarm => slice::iterations_bound(config.train.iterations, candidates) as u64,
    }
}
