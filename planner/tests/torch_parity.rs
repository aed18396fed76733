//! The native LSTM against the libtorch one (feature `torch`): same weights,
//! same batch of episodes → the same log-probabilities and the same gradient
//! of the paper's estimator.
#![cfg(feature = "torch")]

use planner::evaluate::Objective;
use planner::lstm::{token, BackwardWork, ACTIONS, START_TOKEN};
use planner::torch_lstm::TorchLstm;
use planner::train::{initial_network, score, Estimator, Pool, Rollout, TrainConfig};
use shared::model::Model;
use shared::scenario::builtin;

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
    let (mut filter, mut step) = (Objective::Type.filter(&model), Vec::new());
    let h: Vec<f64> = (0..m).map(|b| score(&model, Objective::Type, &pool, b, &[(sensor, &rollout)], b, &mut filter, &mut step).entropy_bits).collect();
    let weights: Vec<f32> = h.iter().map(|x| (x / m as f64) as f32).collect();

    let steps = model.horizon();
    let n_obs = model.observation_count();
    let mut tokens = vec![START_TOKEN; m];
    for t in 1..steps {
        for b in 0..m {
            let i = (t - 1) * m + b;
            tokens.push(token(rollout.actions[i], rollout.observations[i], n_obs));
        }
    }
    let actions: Vec<u8> = rollout.actions.iter().map(|a| a.index() as u8).collect();

    // Native.
    let native_logp: Vec<f32> = rollout.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).map(|(a, p)| p[a.index()].ln()).collect();
    let mut dl = vec![0.0f32; rollout.trace.probs.len()];
    for (i, (a, p)) in rollout.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).enumerate() {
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
    use planner::train::{evaluate_on_pool, train_candidate, Backend};
    tch::set_num_threads(1);
    let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
    let sensor = model.sensor_index(4).unwrap();
    let base = TrainConfig { iterations: 150, samples: 50, learning_rate: 3e-3, embedding: 32, hidden: 32, ..TrainConfig::paper(Objective::Type, Estimator::Baseline) };
    let pool = Pool::generate(&model, 5, &[], 0, base.iterations * base.samples);
    let eval = Pool::generate(&model, 77, &[], 0, 3000);
    let mut results = Vec::new();
    for backend in [Backend::Native, Backend::TorchCpu] {
        let trained = train_candidate(&model, &pool, sensor, &TrainConfig { backend, ..base }, 1, &|| {});
        let o = evaluate_on_pool(&model, Objective::Type, &eval, &[(sensor, &trained.lstm)]);
        let h: Vec<f64> = o.iter().map(|o| o.entropy_bits).collect();
        let mean = h.iter().sum::<f64>() / h.len() as f64;
        let se = (h.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (h.len() - 1) as f64 / h.len() as f64).sqrt();
        eprintln!("{backend:?}: H = {mean:.4} ± {se:.4} bits after training, {:.2} ms per iteration", trained.ms_per_iteration);
        results.push((mean, se, trained.curve[0]));
    }
    let (a, b) = (results[0], results[1]);
    assert_eq!(a.2, b.2, "the first iteration sees the same batch and the same initial policy");
    assert!((a.0 - b.0).abs() < 3.0 * (a.1 * a.1 + b.1 * b.1).sqrt() + 0.01, "native {} vs torch {}", a.0, b.0);
    assert!(a.0 < 0.56 && b.0 < 0.56, "both trained (untrained: about 0.565)");
}
