//! The policy-gradient estimators are unbiased: on `tiny`, the mean of each
//! estimator's gradient over many batches, projected on random directions,
//! matches the exact directional derivative of `E[H(Z | Y)]`, computed by
//! central finite differences of exact enumeration, for a sensor alone and
//! beside a frozen one.

use planner::evaluation::exact::exact;
use planner::training::lstm::{FrozenLstm, Lstm, LstmShape, TokenMap};
use planner::training::episodes::Pool;
use planner::policy::team::Participant;
use planner::training::estimators::estimated_gradient;
use planner::training::config::{Estimator, TrainConfig};
use rand::{Rng, SeedableRng};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::{Estimate, Objective};

/// Exact `E[H(· | Y)]` of `lstm` as model sensor `sensor`, beside `frozen` (model position, network).
fn exact_value(model: &Model, sensor: usize, lstm: &Lstm, frozen: Option<(usize, &Lstm)>, objective: Objective) -> f64 {
    let policy = FrozenLstm::new(lstm.clone());
    let other = frozen.map(|(s, l)| (s, FrozenLstm::new(l.clone())));
    let mut participants: Vec<Participant> = other.iter().map(|(s, p)| Participant { sensor: *s, policy: p as &dyn planner::policy::SensingPolicy }).collect();
    participants.push(Participant { sensor, policy: &policy });
    exact(model, &participants, objective, 50_000_000).unwrap().entropy_bits
}

fn shifted(lstm: &Lstm, direction: &[f32], by: f32) -> Lstm {
    let params: Vec<f32> = lstm.parameters().iter().zip(direction).map(|(p, d)| p + by * d).collect();
    Lstm::from_parameters(lstm.shape(), params).unwrap()
}

#[test]
fn every_estimator_matches_the_exact_gradient_in_expectation() {
    let model = Model::new(&builtin("tiny").unwrap()).unwrap();
    let sensor = 2;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    // A small network with large enough weights that its policy is far from uniform.
    let shape = LstmShape { tokens: TokenMap::of(&model, sensor), embedding: 3, hidden: 3 };
    let lstm = Lstm::init(shape, &mut rng);
    let lstm = shifted(&lstm, &(0..lstm.parameters().len()).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>(), 1.0);
    let directions: Vec<Vec<f32>> = (0..2).map(|_| (0..lstm.parameters().len()).map(|_| rng.random_range(-1.0f32..1.0)).collect()).collect();

    let (batches, m) = (400, 250);
    // Alone, and beside a frozen sensor whose observations the lookahead conditions on.
    let frozen_lstm = Lstm::init(LstmShape { tokens: TokenMap::of(&model, 0), embedding: 3, hidden: 3 }, &mut rng);
    let frozen_lstm = shifted(&frozen_lstm, &(0..frozen_lstm.parameters().len()).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>(), 1.0);
    for frozen in [None, Some((0usize, &frozen_lstm))] {
        let pool = Pool::generate(&model, 5, &frozen.iter().copied().collect::<Vec<_>>(), 0, batches * m);
        let objectives: &[Objective] = if frozen.is_some() { &[Objective::Type] } else { &[Objective::Type, Objective::Trajectory] };
        for &objective in objectives {
            // Beside a frozen sensor, exact enumeration is costlier: one direction.
            for direction in &directions[..if frozen.is_some() { 1 } else { 2 }] {
                let eps = 1e-2;
                let value = |by: f32| exact_value(&model, sensor, &shifted(&lstm, direction, by), frozen, objective);
                let exact_slope = (value(eps) - value(-eps)) / (2.0 * eps as f64);
                // The counterfactual estimator at one step per episode and at three.
                let variants = Estimator::ALL.into_iter().map(|e| (e, 1)).chain([(Estimator::Counterfactual, 3)]);
                for (estimator, branch_steps) in variants {
                    let config = TrainConfig { samples: m, estimator, objective, embedding: 3, hidden: 3, branch_steps, ..TrainConfig::paper(objective, estimator) };
                    let slopes: Vec<f64> = (0..batches)
                        .map(|i| estimated_gradient(&model, &pool, sensor, &config, &lstm, i * m).iter().zip(direction).map(|(g, d)| (*g as f64) * (*d as f64)).sum())
                        .collect();
                    let e = Estimate::of(slopes.iter().copied());
                    let with = if frozen.is_some() { "beside sensor 0" } else { "alone" };
                    eprintln!("{objective} {with} {} ({branch_steps} step): {} ± {} (exact {exact_slope})", estimator.name(), e.mean, e.std_error);
                    assert!(
                        (e.mean - exact_slope).abs() < 4.0 * e.std_error + 1e-4,
                        "{objective} {with} {}: estimated slope {} ± {} against the exact {exact_slope}",
                        estimator.name(),
                        e.mean,
                        e.std_error
                    );
                    // The test has power: the slope is several standard errors away from zero.
                    assert!(exact_slope.abs() > 4.0 * e.std_error, "{objective} {with} {}: slope {exact_slope} too small to test against ± {}", estimator.name(), e.std_error);
                }
            }
        }
    }
}
