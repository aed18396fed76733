//! The native LSTM against the libtorch one (feature `torch`): same weights,
//! same batch of episodes → the same log-probabilities and the same gradient
//! of the paper's estimator.
#![cfg(feature = "torch")]

use planner::training::lstm::{BackwardWork, ACTIONS};
use planner::training::torch_lstm::TorchLstm;
use planner::training::rollout::Rollout;
use planner::training::episodes::Pool;
use planner::training::scorer::Scorer;
use planner::training::warm_start::initial_network;
use planner::training::config::{Estimator, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::{Estimate, Objective};

fn relative(a: &[f32], b: &[f32]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (num / den).sqrt()
}

#[test]
fn log_probabilities_and_gradients_agree() {
    tch::set_num_threads(1);
    let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
    let config = TrainConfig::paper(Objective::Type, Estimator::Paper);
    let sensor = model.sensor_index(4).unwrap();
    let lstm = initial_network(&model, &config, sensor, 3);
    let m = 100;
    let pool = Pool::generate(&model, 1, &[], 0, m);
    let mut rollout = Rollout::default();
    rollout.run(&model, &lstm, sensor, pool.seed(), 0..m as u64, |b, t| pool.state(b, t));
    // The paper's weights H(Z|y)/M for this batch.
    let h: Vec<f64> = Scorer::new(&model, Objective::Type).score(&pool, 0, m, &[(sensor, &rollout.record)], None).iter().map(|o| o.entropy_bits).collect();
    let weights: Vec<f32> = h.iter().map(|x| (x / m as f64) as f32).collect();

    let record = &rollout.record;
    let tokens = record.tokens(&lstm.shape().tokens);
    let actions: Vec<u8> = record.actions.iter().map(|a| a.index() as u8).collect();

    // Native.
    let native_logp: Vec<f32> = record.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).map(|(a, p)| p[a.index()].ln()).collect();
    let mut dl = vec![0.0f32; rollout.trace.probs.len()];
    for (i, (a, p)) in record.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).enumerate() {
        for k in 0..ACTIONS {
            dl[i * ACTIONS + k] = weights[i % m] * (if k == a.index() { 1.0 } else { 0.0 } - p[k]);
        }
    }
    let mut native_grad = vec![0.0f32; lstm.parameters().len()];
    lstm.backward(&rollout.trace, &rollout.table, &dl, &mut native_grad, &mut BackwardWork::default());

    // libtorch.
    let mut torch = TorchLstm::from_native(&lstm, tch::Device::Cpu);
    let (torch_logp, torch_grad) = torch.gradient(&tokens, &actions, m, &weights);

    let e_logp = relative(&native_logp, &torch_logp);
    let e_grad = relative(&native_grad, &torch_grad);
    eprintln!("relative error: log-probabilities {e_logp:.2e}, gradient {e_grad:.2e}");
    assert!(e_logp <= 1e-4, "log-probabilities differ: {e_logp}");
    assert!(e_grad <= 1e-4, "gradients differ: {e_grad}");
    assert!(native_grad.iter().any(|g| *g != 0.0));
}

#[test]
fn short_trainings_with_either_backend_reach_the_same_entropy() {
    use planner::training::scorer::evaluate_on_pool;
    use planner::training::train::train_candidate;
    use planner::training::config::Backend;
    tch::set_num_threads(1);
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let sensor = model.sensor_index(4).unwrap();
    // The counterfactual estimator takes another path with the torch backend: its branches start from
    // the native network's replay of the batch, not from the learner's own trace.
    for estimator in [Estimator::Baseline, Estimator::Counterfactual] {
        let base = TrainConfig { iterations: 150, samples: 50, learning_rate: 3e-3, embedding: 32, hidden: 32, ..TrainConfig::paper(Objective::Type, estimator) };
        let pool = planner::training::episodes::Episodes::new(&model, 5, &[], base.iterations * base.samples, base.samples);
        let eval = Pool::generate(&model, 77, &[], 0, 3000);
        let entropies = |lstm: &planner::training::lstm::Lstm| -> Vec<f64> { evaluate_on_pool(&model, Objective::Type, &eval, &[(sensor, lstm)]).iter().map(|o| o.entropy_bits).collect() };
        let untrained = entropies(&initial_network(&model, &base, sensor, 1));
        let mut results = Vec::new();
        for backend in [Backend::Native, Backend::TorchCpu] {
            let trained = train_candidate(&model, &pool, sensor, &TrainConfig { backend, ..base }, 1, &|| {});
            let h = entropies(&trained.lstm);
            // Trained beyond noise: paired against the initial network on the same episodes.
            let gain = Estimate::paired_difference(&untrained, &h);
            eprintln!("{estimator:?}, {backend:?}: H = {:.4} bits after training, {:+.4} ± {:.4} below the initial network, {:.2} ms per iteration", Estimate::of(h.iter().copied()).mean, gain.mean, gain.std_error, trained.ms_per_iteration);
            assert!(gain.mean > 4.0 * gain.std_error, "{estimator:?}, {backend:?} did not train: {} ± {}", gain.mean, gain.std_error);
            results.push((h, trained.curve[0]));
        }
        assert_eq!(results[0].1, results[1].1, "the first iteration sees the same batch and the same initial policy");
        // The two trainings part by rounding, so they end in nearby, not equal, policies.
        let d = Estimate::paired_difference(&results[0].0, &results[1].0);
        assert!(d.mean.abs() < 3.0 * d.std_error + 0.01, "{estimator:?}: native − torch = {} ± {}", d.mean, d.std_error);
    }
}

/// Both learners, started from the same network on the same episodes, draw
/// the same actions and take the same first Adam step.
#[test]
fn learners_act_and_step_alike() {
    use planner::training::config::{learner, Backend};
    tch::set_num_threads(1);
    let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
    let config = TrainConfig { learning_rate: 1e-2, ..TrainConfig::paper(Objective::Type, Estimator::Baseline) };
    let sensor = model.sensor_index(6).unwrap();
    let start = initial_network(&model, &config, sensor, 8);
    let m = 200;
    let pool = Pool::generate(&model, 4, &[], 0, m);
    // One weight per step and episode, step-major, varying along both; and an exact term over the views.
    let sampled: Vec<f64> = (0..m * model.horizon()).map(|i| (((i % m) * 37 % 11 + i / m) as f64 - 5.0) / 50.0).collect();
    let views: Vec<f64> = (0..m * model.horizon() * shared::ViewAction::COUNT).map(|i| ((i * 13 % 7) as f64 - 3.0) / 40.0).collect();
    let weights = planner::training::learner::Direction { sampled, views };
    let mut after = Vec::new();
    let mut records = Vec::new();
    for backend in [Backend::Native, Backend::TorchCpu] {
        let mut l = learner(start.clone(), &TrainConfig { backend, ..config }, config.learning_rate);
        l.act(&model, sensor, pool.seed(), 0..m as u64, &|b, t| pool.state(b, t));
        records.push(l.record().clone());
        l.descend(&weights);
        after.push(l.network());
    }
    let differing = (0..m).filter(|&b| (0..model.horizon()).any(|t| records[0].actions[t * m + b] != records[1].actions[t * m + b])).count();
    eprintln!("{differing} of {m} episodes drew a different action");
    assert!(differing <= m / 100, "{differing} of {m} episodes differ");
    assert_eq!(records[0].batch, m);
    assert_eq!(records[0].actions.len(), m * model.horizon());
    if differing == 0 {
        let step = |l: &planner::training::lstm::Lstm| -> Vec<f32> { l.parameters().iter().zip(start.parameters()).map(|(a, b)| a - b).collect() };
        let (native, torch) = (step(&after[0]), step(&after[1]));
        let e = relative(&native, &torch);
        eprintln!("first Adam step: relative difference {e:.2e}");
        assert!(e <= 1e-3, "first steps differ: {e}");
        assert!(native.iter().any(|d| *d != 0.0));
    }
}

/// The torch network through the [`SensingPolicy`] trait steps exactly
/// like the native [`FrozenLstm`].
#[test]
fn torch_policy_steps_like_the_frozen_lstm() {
    use planner::training::lstm::FrozenLstm;
    use planner::policy::{draw_action, SensingPolicy};
    use planner::training::torch_lstm::TorchPolicy;
    use rand::{Rng, SeedableRng};
    let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
    let config = TrainConfig { embedding: 24, hidden: 16, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
    let lstm = initial_network(&model, &config, 2, 5);
    let (native, torch) = (FrozenLstm::new(lstm.clone()), TorchPolicy::new(&lstm));
    assert_eq!(native.memory_len(), torch.memory_len());
    let (mut a, mut b) = (vec![0.0; native.memory_len()], vec![0.0; torch.memory_len()]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut worst = 0.0f64;
    for _episode in 0..20 {
        native.reset(&mut a);
        torch.reset(&mut b);
        for _t in 0..model.horizon() {
            let (p, q) = (native.action_probabilities(&a), torch.action_probabilities(&b));
            worst = p.iter().zip(&q).map(|(x, y)| (x - y).abs()).fold(worst, f64::max);
            let action = draw_action(&p, rng.random());
            // Nothing, or any cell of the view taken.
            let cells = model.sensors()[2].view_cells(action);
            let pick = rng.random_range(0..=cells.len());
            let observation = if pick == cells.len() { shared::Observation::NULL } else { shared::Observation(cells[pick] + 1) };
            native.observe(&mut a, action, observation);
            torch.observe(&mut b, action, observation);
        }
    }
    eprintln!("largest probability difference {worst:.2e}");
    assert!(worst <= 1e-5, "{worst}");
}

/// A weights file written by the planner is read by libtorch's own
/// safetensors reader into the PyTorch names, shapes and values.
#[test]
fn weights_load_in_libtorch() {
    use planner::training::weights::{load, save, WeightsInfo};
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let config = TrainConfig { embedding: 8, hidden: 12, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
    let lstm = initial_network(&model, &config, 3, 2);
    let dir = std::env::temp_dir().join(format!("imas2-torch-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sensor.safetensors");
    save(&path, &lstm, &WeightsInfo { sensor: 3, scenario_fingerprint: 1, shape: lstm.shape() }).unwrap();
    let tensors = tch::Tensor::read_safetensors(&path).unwrap();
    for (name, dims, range) in lstm.shape().tensors() {
        let (_, t) = tensors.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("{name} missing"));
        assert_eq!(t.size(), dims.iter().map(|&d| d as i64).collect::<Vec<_>>(), "{name}");
        assert_eq!(Vec::<f32>::try_from(t.flatten(0, -1)).unwrap(), lstm.parameters()[range].to_vec(), "{name}");
    }
    // And back: the libtorch network converts to the same native one.
    let back = planner::training::torch_lstm::TorchLstm::from_native(&load(&path).unwrap().0, tch::Device::Cpu).to_native();
    assert_eq!(back.parameters(), lstm.parameters());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Evaluating a plan's LSTMs through libtorch, episode by episode, gives the
/// native batched evaluation.
#[test]
fn plan_evaluation_agrees_between_backends() {
    let scenario = builtin("paper-stoch-small").unwrap();
    let model = Model::new(&scenario).unwrap();
    let config = TrainConfig { embedding: 16, hidden: 16, ..TrainConfig::paper(Objective::Type, Estimator::Paper) };
    let policies: Vec<(u32, planner::training::lstm::Lstm)> = [2u32, 5].iter().map(|&id| (id, initial_network(&model, &config, model.sensor_index(id).unwrap(), id as u64))).collect();
    let native = planner::selection::plan::evaluate_plan(&scenario, &policies, Objective::Type, 400, 3).unwrap();
    let torch = planner::training::torch_lstm::evaluate_plan(&scenario, &policies, Objective::Type, 400, 3).unwrap();
    eprintln!("native {} bits, torch {} bits", native.entropy_bits, torch.entropy_bits);
    assert!((native.entropy_bits - torch.entropy_bits).abs() <= 1e-4, "{} vs {}", native.entropy_bits, torch.entropy_bits);
    assert_eq!(native.accuracy, torch.accuracy);
}

/// The IPG baseline trains on either backend: the same first batch, and
/// after a short training entropies that agree within noise.
#[test]
fn independent_training_runs_on_either_backend() {
    use planner::training::train::train_independent;
    use planner::training::config::Backend;
    tch::set_num_threads(1);
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let sensors = [model.sensor_index(2).unwrap(), model.sensor_index(4).unwrap()];
    let base = TrainConfig { iterations: 60, samples: 50, learning_rate: 3e-3, embedding: 16, hidden: 16, ..TrainConfig::paper(Objective::Type, Estimator::Baseline) };
    let robot = planner::training::episodes::Episodes::new(&model, 6, &[], base.iterations * base.samples, base.samples);
    let curves: Vec<Vec<f64>> = [Backend::Native, Backend::TorchCpu]
        .into_iter()
        .map(|backend| train_independent(&model, &robot, &sensors, &TrainConfig { backend, ..base }, 2, &|| {}).remove(0).curve)
        .collect();
    assert_eq!(curves[0][0], curves[1][0], "same initial policies on the same batch");
    let tail = |c: &[f64]| c[40..].iter().sum::<f64>() / 20.0;
    eprintln!("last 20 iterations: native {:.4}, torch {:.4} bits", tail(&curves[0]), tail(&curves[1]));
    assert!((tail(&curves[0]) - tail(&curves[1])).abs() < 0.05);
}
