//! Training does what it claims: the entropy of a trained policy is lower than
//! the untrained one's, and the baselines run end to end.

use planner::selection::baseline::{brute_force, ipg, select, Selector};
use planner::progress::Quiet;
use planner::training::scorer::evaluate_on_pool;
use planner::training::episodes::{Episodes, Pool};
use planner::training::train::train_candidate;
use planner::training::warm_start::initial_network;
use planner::training::config::{Estimator, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;

fn mean_entropy(o: &[shared::world::Outcome]) -> f64 {
    o.iter().map(|o| o.entropy_bits).sum::<f64>() / o.len() as f64
}

#[test]
fn training_lowers_the_entropy_for_both_estimators_and_objectives() {
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let sensor = model.sensor_index(4).unwrap();
    let eval = Pool::generate(&model, 77, &[], 0, 3000);
    for (objective, estimator) in [(Objective::Type, Estimator::Baseline), (Objective::Type, Estimator::Paper), (Objective::Trajectory, Estimator::Baseline)] {
        let config = TrainConfig { iterations: 250, samples: 100, learning_rate: 3e-3, estimator, objective, embedding: 32, hidden: 32, backend: Default::default(), imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
        let pool = Episodes::new(&model, 5, &[], config.iterations * config.samples, config.samples);
        let before = initial_network(&model, &config, sensor, 1);
        let trained = train_candidate(&model, &pool, sensor, &config, 1, &|| {});
        let h0 = evaluate_on_pool(&model, objective, &eval, &[(sensor, &before)]);
        let h1 = evaluate_on_pool(&model, objective, &eval, &[(sensor, &trained.lstm)]);
        let (h0, h1) = (mean_entropy(&h0), mean_entropy(&h1));
        // Common random numbers make the difference precise; demand a clear drop.
        assert!(h1 < h0 - 0.02, "{objective:?}/{estimator:?}: {h0} -> {h1}");
        assert_eq!(trained.curve.len(), 250);
    }
}

#[test]
fn selectors() {
    let s = builtin("paper-stoch-large").unwrap();
    let all: Vec<u32> = (0..9).collect();
    let v = select(&s, &all, 5, Selector::Visibility, 0).unwrap();
    assert_eq!(v.len(), 5);
    // Greedy coverage starts with a sensor whose four views cover the most cells: sensor 4 or 5 sit in open ground.
    let model = Model::new(&s).unwrap();
    let cover = |id: u32| {
        let sm = &model.sensors()[model.sensor_index(id).unwrap()];
        shared::ViewAction::ALL.iter().flat_map(|&a| sm.view_cells(a).to_vec()).collect::<std::collections::BTreeSet<_>>().len()
    };
    let best_single = all.iter().map(|&i| cover(i)).max().unwrap();
    assert_eq!(cover(v[0]), best_single);
    let r1 = select(&s, &all, 5, Selector::Random, 3).unwrap();
    assert_eq!(r1, select(&s, &all, 5, Selector::Random, 3).unwrap(), "seeded");
    let mut sorted = r1.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), 5, "distinct sensors");
    assert!(select(&s, &all, 10, Selector::Random, 3).is_err());
}

#[test]
fn ipg_and_brute_force_run_end_to_end() {
    let s = builtin("paper-det-small").unwrap();
    let config = TrainConfig { iterations: 20, samples: 30, learning_rate: 1e-3, estimator: Estimator::Paper, objective: Objective::Type, embedding: 16, hidden: 16, backend: Default::default(), imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let out = std::env::temp_dir().join(format!("imas2-bf-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let r = ipg(Some(&out.join("ipg")), &s, &[2, 4], "fixed", &config, 400, 1, &Quiet).unwrap();
    assert_eq!(r.curve.len(), 20);
    assert!(out.join("ipg/baseline.json").exists() && out.join("ipg/policies/sensor-4.safetensors").exists());
    // The saved policies are the evaluated ones: re-evaluated from their files on the same final episodes,
    // they give the report's numbers exactly.
    let model = Model::new(&s).unwrap();
    let policies: Vec<(u32, planner::training::lstm::Lstm)> = [2u32, 4].iter().map(|&id| (id, planner::training::weights::load(&out.join(format!("ipg/policies/sensor-{id}.safetensors"))).unwrap().0)).collect();
    let final_seed = shared::world::derive_seed(1, shared::world::SeedPurpose::Final, 0);
    let again = shared::world::Evaluation::from_outcomes(&model, Objective::Type, &planner::selection::plan::plan_outcomes(&model, &policies, Objective::Type, 400, final_seed).unwrap());
    assert_eq!(again, r.evaluation);
    let bf = brute_force(&out.join("bf"), &s, &[2, 4, 6], 2, &config, 400, 1, &Quiet).unwrap();
    assert_eq!(bf.sets.len(), 3);
    let best = bf.sets.iter().map(|x| x.score.entropy_bits).fold(f64::INFINITY, f64::min);
    assert_eq!(bf.best_entropy_bits, best);
    assert!(bf.greedy_to_optimum_ratio > 0.0 && bf.greedy_to_optimum_ratio <= 1.0 + 1e-12);
    // The greedy side of the comparison is the plan brute force ran, read back from its own plan.json.
    let greedy: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("bf/imas2/plan.json")).unwrap()).unwrap();
    assert_eq!(greedy["evaluation"]["entropy_bits"].as_f64().unwrap(), bf.greedy_entropy_bits);
    assert_eq!(greedy["selected"], serde_json::json!(bf.greedy_set));
    assert_eq!(bf.greedy_set.len(), 2);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_training_handed_over_with_its_optimiser_state_goes_on_exactly() {
    use planner::training::train::CandidateTrainer;
    let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
    let sensor = model.sensor_index(2).unwrap();
    let config = TrainConfig { iterations: 12, samples: 30, learning_rate: 3e-3, estimator: Estimator::Stepwise, objective: Objective::Type, embedding: 8, hidden: 8, backend: Default::default(), imitate_myopic: 0, keep_warm_start: false, branch_steps: 1, imitation_learning_rate: None, imitation_smoothing: 0.0, teacher: Default::default() };
    let pool = Episodes::new(&model, 5, &[], config.iterations * config.samples, config.samples);
    let start = initial_network(&model, &config, sensor, 1);
    let mut whole = CandidateTrainer::from_network(&model, &pool, sensor, &config, start.clone());
    let whole_curve: Vec<f64> = (0..12).map(|it| whole.iteration(it)).collect();
    // Six iterations here, then the network and Adam's state into a new trainer for the other six.
    let mut first = CandidateTrainer::from_network(&model, &pool, sensor, &config, start.clone());
    let mut curve: Vec<f64> = (0..6).map(|it| first.iteration(it)).collect();
    let mut second = CandidateTrainer::from_network(&model, &pool, sensor, &config, first.network());
    second.restore_optimiser(first.optimiser_state().unwrap()).unwrap();
    curve.extend((6..12).map(|it| second.iteration(it)));
    assert_eq!(curve, whole_curve);
    assert!(second.network() == whole.network(), "the handed-over training ended elsewhere");
    // Without the optimiser's state it does not: the state is what carries the training on.
    let mut fresh = CandidateTrainer::from_network(&model, &pool, sensor, &config, first.network());
    let _: Vec<f64> = (6..12).map(|it| fresh.iteration(it)).collect();
    assert!(fresh.network() != whole.network());
    // A state for another network is refused.
    let other = TrainConfig { hidden: 9, ..config };
    let mut wrong = CandidateTrainer::from_network(&model, &pool, sensor, &other, initial_network(&model, &other, sensor, 1));
    assert!(wrong.restore_optimiser(first.optimiser_state().unwrap()).is_err());
}
