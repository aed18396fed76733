//! The policy-gradient estimators are unbiased: on `tiny`, the mean of each
//! estimator's gradient over many batches, projected on random directions,
//! matches the exact directional derivative of `E[H(Z | Y)]`, computed by
//! central finite differences of exact enumeration.

use planner::exact::exact;
use planner::lstm::{FrozenLstm, Lstm, LstmShape, TokenMap};
use planner::rollout::Pool;
use planner::team::Participant;
use planner::train::{estimated_gradient, Estimator, TrainConfig};
use rand::{Rng, SeedableRng};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::{Estimate, Objective};

/// Exact `E[H(· | Y)]` of `lstm` as model sensor `sensor` alone.
fn exact_value(model: &Model, sensor: usize, lstm: &Lstm, objective: Objective) -> f64 {
    let policy = FrozenLstm::new(lstm.clone());
    exact(model, &[Participant { sensor, policy: &policy }], objective, 20_000_000).unwrap().entropy_bits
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
    let pool = Pool::generate(&model, 5, &[], 0, batches * m);
    for objective in [Objective::Type, Objective::Trajectory] {
        for direction in &directions {
            let eps = 1e-2;
            let exact_slope = (exact_value(&model, sensor, &shifted(&lstm, direction, eps), objective) - exact_value(&model, sensor, &shifted(&lstm, direction, -eps), objective)) / (2.0 * eps as f64);
            for estimator in Estimator::ALL {
                let config = TrainConfig { samples: m, estimator, objective, embedding: 3, hidden: 3, ..TrainConfig::paper(objective, estimator) };
                let slopes: Vec<f64> = (0..batches)
                    .map(|i| estimated_gradient(&model, &pool, sensor, &config, &lstm, i * m).iter().zip(direction).map(|(g, d)| (*g as f64) * (*d as f64)).sum())
                    .collect();
                let e = Estimate::of(slopes.iter().copied());
                assert!(
                    (e.mean - exact_slope).abs() < 4.0 * e.std_error + 1e-4,
                    "{objective} {}: estimated slope {} ± {} against the exact {exact_slope}",
                    estimator.name(),
                    e.mean,
                    e.std_error
                );
                // The test has power: the slope is several standard errors away from zero.
                assert!(exact_slope.abs() > 4.0 * e.std_error, "{objective} {}: slope {exact_slope} too small to test against ± {}", estimator.name(), e.std_error);
            }
        }
    }
}
