//! Monte-Carlo estimation of the perception objective and of MAP accuracy.
//!
//! `H(Z | Y) = E_y[H(Z | y)]`: each sampled episode's observations go through
//! the exact forward filter, which gives `H(Z | y)` (or `H(X_e | y)`) exactly;
//! only the outer expectation is Monte Carlo. Episodes are evaluated in
//! parallel and reduced in episode order, so the result is bit-identical for
//! any number of threads.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use shared::filter::{FilterError, ForwardFilter, SensorObservation};
use shared::model::Model;

use crate::episode::{Episode, Participant, Sampler};

/// What the sensors try to infer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The robot's type `Z`: minimise `H(Z | Y)` (the paper's experiment).
    Type,
    /// The robot's whole trajectory `X_e` (cells and type): minimise `H(X_e | Y)`.
    Trajectory,
}

impl Objective {
    /// A filter able to score this objective.
    pub fn filter(self, model: &Model) -> ForwardFilter<'_> {
        match self {
            Objective::Type => ForwardFilter::new(model),
            Objective::Trajectory => ForwardFilter::with_trajectory_entropy(model),
        }
    }

    /// The objective's value for the filter's current posterior, in bits.
    pub fn entropy_bits(self, filter: &mut ForwardFilter<'_>) -> f64 {
        match self {
            Objective::Type => filter.type_entropy_bits(),
            Objective::Trajectory => filter.trajectory_entropy_bits().expect("filter built by Objective::filter"),
        }
    }
}

/// What one episode contributes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// `H(Z | y)` or `H(X_e | y)` for this episode's observations, bits.
    pub entropy_bits: f64,
    /// The robot's true type.
    pub true_type: usize,
    /// The MAP type given the observations.
    pub map_type: usize,
}

/// Runs the filter over one sampled episode.
pub fn score_episode(
    model: &Model,
    participants: &[Participant<'_>],
    episode: &Episode,
    objective: Objective,
    filter: &mut ForwardFilter<'_>,
    step_buffer: &mut Vec<SensorObservation>,
) -> Result<Outcome, FilterError> {
    let n = participants.len();
    filter.reset();
    for t in 0..episode.states.len() {
        step_buffer.clear();
        for (k, p) in participants.iter().enumerate() {
            step_buffer.push(SensorObservation {
                sensor: p.sensor,
                action: episode.actions[t * n + k],
                observation: episode.observations[t * n + k],
            });
        }
        filter.step(step_buffer)?;
    }
    Ok(Outcome {
        entropy_bits: objective.entropy_bits(filter),
        true_type: episode.true_type(model),
        map_type: filter.map_type(),
    })
}

/// Samples episodes `0..samples` of `seed` and scores each, in parallel, in order.
pub fn outcomes(
    model: &Model,
    participants: &[Participant<'_>],
    objective: Objective,
    samples: usize,
    seed: u64,
) -> Result<Vec<Outcome>, FilterError> {
    (0..samples as u64)
        .into_par_iter()
        .map_init(
            || (Sampler::default(), Episode::default(), objective.filter(model), Vec::new()),
            |(sampler, episode, filter, buf), i| {
                sampler.sample_into(model, participants, seed, i, episode);
                score_episode(model, participants, episode, objective, filter, buf)
            },
        )
        .collect()
}

/// The Monte-Carlo estimate and its uncertainty.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Which entropy `entropy_bits` is.
    pub objective: Objective,
    /// Number of episodes.
    pub samples: usize,
    /// Mean of `H(· | y)` over the episodes, bits.
    pub entropy_bits: f64,
    /// Standard error of that mean (sample standard deviation / √samples).
    pub std_error: f64,
    /// Fraction of episodes whose MAP type is the true type.
    pub accuracy: f64,
    /// Standard error of the accuracy.
    pub accuracy_std_error: f64,
    /// `confusion[true][predicted]` episode counts.
    pub confusion: Vec<Vec<u64>>,
    /// Type names, indexing `confusion`.
    pub type_names: Vec<String>,
}

impl Evaluation {
    /// Reduces outcomes, in order.
    pub fn from_outcomes(model: &Model, objective: Objective, outcomes: &[Outcome]) -> Evaluation {
        let n = outcomes.len();
        let k = model.type_count();
        let mut confusion = vec![vec![0u64; k]; k];
        let mut sum = 0.0;
        let mut correct = 0usize;
        for o in outcomes {
            sum += o.entropy_bits;
            confusion[o.true_type][o.map_type] += 1;
            correct += (o.true_type == o.map_type) as usize;
        }
        let nf = n.max(1) as f64;
        let mean = sum / nf;
        let var = if n > 1 {
            outcomes.iter().map(|o| (o.entropy_bits - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        let accuracy = correct as f64 / nf;
        Evaluation {
            objective,
            samples: n,
            entropy_bits: mean,
            std_error: (var / nf).sqrt(),
            accuracy,
            accuracy_std_error: (accuracy * (1.0 - accuracy) / nf).sqrt(),
            confusion,
            type_names: model.type_names().to_vec(),
        }
    }
}

/// Estimates the objective of `participants` on `samples` episodes of `seed`.
pub fn evaluate(
    model: &Model,
    participants: &[Participant<'_>],
    objective: Objective,
    samples: usize,
    seed: u64,
) -> Result<Evaluation, FilterError> {
    let o = outcomes(model, participants, objective, samples, seed)?;
    Ok(Evaluation::from_outcomes(model, objective, &o))
}
