//! Exact `H(Z | Y)` or `H(X_e | Y)` by enumerating every joint
//! action–observation sequence, for tiny scenarios.
//!
//! This is the independent reference the tests hold the Monte-Carlo
//! estimator and the filter to. The enumeration walks the tree of joint
//! `(action, observation)` choices of all participants, step by step, pruning
//! branches of probability zero; its size is exponential in the horizon, so it
//! refuses to go past a leaf budget. Each leaf's posterior is the filter's, which
//! drops the states of negligible mass (`shared::filter`): a branch possible only
//! through them counts as impossible, and `total_probability` falls short of 1 by
//! as little.

use shared::filter::{FilterError, ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::Objective;
use shared::{Observation, ViewAction};

use crate::policy::team::Participant;

/// The exact value of the objective and of the MAP accuracy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exact {
    /// `E_y[H(· | y)]`, bits.
    pub entropy_bits: f64,
    /// `P(MAP(y) = Z)`.
    pub accuracy: f64,
    /// Total probability of the enumerated leaves (1 up to rounding).
    pub total_probability: f64,
    /// Number of leaves enumerated.
    pub leaves: usize,
    /// Filter steps tried, impossible branches included: the work done.
    pub steps: usize,
}

/// Why the enumeration stopped.
#[derive(Debug, thiserror::Error)]
pub enum ExactError {
    /// More filter steps than allowed (impossible branches count: they cost as much to try).
    #[error("more than {0} filter steps: the scenario and policies are too large to enumerate")]
    TooLarge(usize),
    /// A filter failure (a bug: enumerated observations are possible by construction).
    #[error(transparent)]
    Filter(#[from] FilterError),
}

struct Walk<'a, 'm> {
    model: &'m Model,
    participants: &'a [Participant<'a>],
    objective: Objective,
    max_steps: usize,
    result: Exact,
}

/// Enumerates exactly; gives up as soon as it has tried `max_steps` filter
/// steps (possible or not), so the work is bounded whatever the model.
pub fn exact(model: &Model, participants: &[Participant<'_>], objective: Objective, max_steps: usize) -> Result<Exact, ExactError> {
    let mut walk = Walk {
        model,
        participants,
        objective,
        max_steps,
        result: Exact { entropy_bits: 0.0, accuracy: 0.0, total_probability: 0.0, leaves: 0, steps: 0 },
    };
    let memories = participants
        .iter()
        .map(|p| {
            let mut m = vec![0.0; p.policy.memory_len()];
            p.policy.reset(&mut m);
            m
        })
        .collect();
    walk.recurse(objective.filter(model), memories, 1.0)?;
    Ok(walk.result)
}

impl<'m> Walk<'_, 'm> {
    fn recurse(&mut self, filter: ForwardFilter<'m>, memories: Vec<Vec<f32>>, weight: f64) -> Result<(), ExactError> {
        if filter.steps() == self.model.horizon() {
            let mut filter = filter;
            self.result.leaves += 1;
            let h = self.objective.entropy_bits(&mut filter);
            let map = filter.map_type();
            self.result.entropy_bits += weight * h;
            self.result.accuracy += weight * filter.type_posterior()[map];
            self.result.total_probability += weight;
            return Ok(());
        }
        // Each participant's options: (action, its probability, observation).
        let options: Vec<Vec<(ViewAction, f64, Observation)>> = self
            .participants
            .iter()
            .zip(&memories)
            .map(|(p, m)| {
                let probs = p.policy.action_probabilities(m);
                let mut opts = Vec::new();
                for a in ViewAction::ALL {
                    if probs[a.index()] <= 0.0 {
                        continue;
                    }
                    opts.push((a, probs[a.index()], Observation::NULL));
                    for &c in self.model.sensors()[p.sensor].view_cells(a) {
                        opts.push((a, probs[a.index()], Observation(c + 1)));
                    }
                }
                opts
            })
            .collect();
        let mut choice = vec![0usize; options.len()];
        let mut step = Vec::with_capacity(options.len());
        loop {
            step.clear();
            let mut action_probability = 1.0;
            for (k, opts) in options.iter().enumerate() {
                let (action, p, observation) = opts[choice[k]];
                action_probability *= p;
                step.push(SensorObservation { sensor: self.participants[k].sensor, action, observation });
            }
            self.result.steps += 1;
            if self.result.steps > self.max_steps {
                return Err(ExactError::TooLarge(self.max_steps));
            }
            let mut next = filter.clone();
            match next.step(&step) {
                Ok(()) => {
                    let p_obs = (next.log2_likelihood() - filter.log2_likelihood()).exp2();
                    let mut next_memories = memories.clone();
                    for (k, o) in step.iter().enumerate() {
                        self.participants[k].policy.observe(&mut next_memories[k], o.action, o.observation);
                    }
                    self.recurse(next, next_memories, weight * action_probability * p_obs)?;
                }
                Err(FilterError::Impossible { .. }) => {}
                Err(e) => return Err(e.into()),
            }
            // Next combination, odometer style.
            let mut k = 0;
            loop {
                if k == choice.len() {
                    return Ok(());
                }
                choice[k] += 1;
                if choice[k] < options[k].len() {
                    break;
                }
                choice[k] = 0;
                k += 1;
            }
        }
    }
}
