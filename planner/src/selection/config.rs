//! Everything that determines a plan's result ([`PlanConfig`]) and how each greedy round spends its
//! training ([`Schedule`]). Not for what a plan found (`crate::selection::report`).

use serde::{Deserialize, Serialize};

use crate::training::config::TrainConfig;

/// Everything that determines a plan's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanConfig {
    /// Candidate sensor ids, in the order given.
    pub candidates: Vec<u32>,
    /// Number of sensors to select.
    pub k: usize,
    /// Training hyper-parameters of every candidate.
    pub train: TrainConfig,
    /// Episodes scoring each trained candidate, and in the final evaluation.
    pub eval_samples: usize,
    /// The user's seed.
    pub seed: u64,
    /// Passes of block-coordinate refinement after the greedy selection (0: none, as the paper).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub refine: usize,
    /// How each round spends its training.
    #[serde(default, skip_serializing_if = "Schedule::is_full")]
    pub schedule: Schedule,
    /// Lazy skipping in a halving race, with this margin in bits (`imas2 plan --lazy MARGIN`; see
    /// [`crate::selection::halving`]); `None`: every remaining candidate races.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lazy_margin_bits: Option<f64>,
    /// Each round, train only this many of the remaining candidates: those whose untrained myopic policy
    /// scores best beside the frozen sensors (`imas2 plan --shortlist K`; [`crate::selection::round::shortlist`]);
    /// `None`: every remaining candidate is trained.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shortlist: Option<usize>,
}

/// How a greedy round spends its training (`imas2 plan --schedule`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// The paper's: every remaining candidate trained for the full `N` iterations from a fresh start.
    #[default]
    Full,
    /// Successive halving, each candidate starting every round from the same network as under `full`:
    /// see [`crate::selection::halving`].
    Halving,
    /// Successive halving, each candidate starting from its own network at the end of the previous round.
    HalvingWarm,
}

impl Schedule {
    /// Every schedule.
    pub const ALL: [Schedule; 3] = [Schedule::Full, Schedule::Halving, Schedule::HalvingWarm];

    /// The name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Schedule::Full => "full",
            Schedule::Halving => "halving",
            Schedule::HalvingWarm => "halving-warm",
        }
    }

    fn is_full(&self) -> bool {
        *self == Schedule::Full
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}
