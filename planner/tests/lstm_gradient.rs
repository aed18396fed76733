//! The hand-written LSTM against an independent, naive f64 implementation:
//! forward values, and back-propagation through time against central finite
//! differences of the reference.

use planner::training::lstm::{BackwardWork, FrozenLstm, InputTable, Lstm, LstmShape, TokenMap, Trace, ACTIONS};
use planner::policy::SensingPolicy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::{Observation, ViewAction};

/// Σ_b w_b Σ_t log π(a_t^b | tokens_{0..=t}^b), computed in f64 straight from the PyTorch equations.
fn reference_objective(shape: LstmShape, params: &[f64], tokens: &[Vec<u32>], actions: &[Vec<usize>], weights: &[f64]) -> f64 {
    let t = shape.tensors();
    let get = |name: &str| &params[t.iter().find(|x| x.0 == name).unwrap().2.clone()];
    let (emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out) = (
        get("embedding.weight"),
        get("lstm.weight_ih_l0"),
        get("lstm.weight_hh_l0"),
        get("lstm.bias_ih_l0"),
        get("lstm.bias_hh_l0"),
        get("head.weight"),
        get("head.bias"),
    );
    let (e, h) = (shape.embedding, shape.hidden);
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    let mut total = 0.0;
    for (b, seq) in tokens.iter().enumerate() {
        let mut hs = vec![0.0; h];
        let mut cs = vec![0.0; h];
        for (step, &tok) in seq.iter().enumerate() {
            let x = &emb[tok as usize * e..(tok as usize + 1) * e];
            let mut pre = vec![0.0; 4 * h];
            for r in 0..4 * h {
                pre[r] = b_ih[r] + b_hh[r];
                for j in 0..e {
                    pre[r] += w_ih[r * e + j] * x[j];
                }
                for j in 0..h {
                    pre[r] += w_hh[r * h + j] * hs[j];
                }
            }
            for j in 0..h {
                let (i, f, g, o) = (sig(pre[j]), sig(pre[h + j]), pre[2 * h + j].tanh(), sig(pre[3 * h + j]));
                cs[j] = f * cs[j] + i * g;
                hs[j] = o * cs[j].tanh();
            }
            let logits: Vec<f64> = (0..ACTIONS).map(|a| b_out[a] + (0..h).map(|j| w_out[a * h + j] * hs[j]).sum::<f64>()).collect();
            let max = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lse = max + logits.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
            total += weights[b] * (logits[actions[b][step]] - lse);
        }
    }
    total
}

fn random_batch(shape: LstmShape, batch: usize, steps: usize, rng: &mut ChaCha8Rng) -> (Vec<Vec<u32>>, Vec<Vec<usize>>, Vec<f64>) {
    let vocab = shape.vocabulary() as u32;
    // A few tokens repeat within and across episodes, as in real batches.
    let tokens = (0..batch).map(|_| (0..steps).map(|t| if t == 0 { 0 } else { rng.random_range(0..vocab.min(7)) * 3 % vocab }).collect()).collect();
    let actions = (0..batch).map(|_| (0..steps).map(|_| rng.random_range(0..ACTIONS)).collect()).collect();
    let weights = (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect();
    (tokens, actions, weights)
}

/// Forward + backward with the production code; returns (objective, gradient).
fn analytic(lstm: &Lstm, tokens: &[Vec<u32>], actions: &[Vec<usize>], weights: &[f64]) -> (f64, Vec<f32>) {
    let (batch, steps) = (tokens.len(), tokens[0].len());
    let mut trace = Trace::default();
    let mut table = InputTable::default();
    trace.start(batch, lstm.shape().hidden);
    let mut objective = 0.0;
    let mut dlogits = vec![0.0f32; steps * batch * ACTIONS];
    for t in 0..steps {
        let step_tokens: Vec<u32> = tokens.iter().map(|s| s[t]).collect();
        let probs = trace.step(lstm, &mut table, &step_tokens).to_vec();
        for b in 0..batch {
            let a = actions[b][t];
            objective += weights[b] * (probs[b * ACTIONS + a] as f64).ln();
            for k in 0..ACTIONS {
                let onehot = if k == a { 1.0 } else { 0.0 };
                dlogits[(t * batch + b) * ACTIONS + k] = (weights[b] * (onehot - probs[b * ACTIONS + k] as f64)) as f32;
            }
        }
    }
    let mut grad = vec![0.0f32; lstm.parameters().len()];
    lstm.backward(&trace, &table, &dlogits, &mut grad, &mut BackwardWork::default());
    (objective, grad)
}

#[test]
fn bptt_matches_finite_differences_of_an_independent_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (shape, batch, steps) in [
        (LstmShape { tokens: TokenMap::with_radius(0), embedding: 6, hidden: 5 }, 3, 4),
        (LstmShape { tokens: TokenMap::with_radius(1), embedding: 4, hidden: 8 }, 5, 7),
    ] {
        let lstm = Lstm::init(shape, &mut rng);
        let (tokens, actions, weights) = random_batch(shape, batch, steps, &mut rng);
        let (objective, grad) = analytic(&lstm, &tokens, &actions, &weights);
        let params: Vec<f64> = lstm.parameters().iter().map(|&p| p as f64).collect();
        let reference = reference_objective(shape, &params, &tokens, &actions, &weights);
        assert!((objective - reference).abs() < 1e-5 * (1.0 + reference.abs()), "forward {objective} vs {reference}");
        let eps = 1e-6;
        let (mut err2, mut norm2) = (0.0, 0.0);
        let mut p = params.clone();
        for i in 0..params.len() {
            p[i] = params[i] + eps;
            let up = reference_objective(shape, &p, &tokens, &actions, &weights);
            p[i] = params[i] - eps;
            let down = reference_objective(shape, &p, &tokens, &actions, &weights);
            p[i] = params[i];
            let fd = (up - down) / (2.0 * eps);
            let d = grad[i] as f64 - fd;
            assert!(d.abs() < 1e-4 + 1e-3 * fd.abs(), "parameter {i}: analytic {} vs finite difference {fd}", grad[i]);
            err2 += d * d;
            norm2 += fd * fd;
        }
        assert!(norm2 > 1e-6, "the gradient must not vanish");
        let rel = (err2 / norm2).sqrt();
        assert!(rel < 1e-4, "relative gradient error {rel}");
    }
}

#[test]
fn one_episode_and_a_batch_agree_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let shape = LstmShape { tokens: TokenMap::with_radius(2), embedding: 64, hidden: 64 };
    let lstm = Lstm::init(shape, &mut rng);
    let (tokens, _, _) = random_batch(shape, 37, 15, &mut rng);
    let run = |seqs: &[Vec<u32>]| -> Vec<f32> {
        let mut trace = Trace::default();
        let mut table = InputTable::default();
        trace.start(seqs.len(), shape.hidden);
        let mut out = vec![];
        for t in 0..seqs[0].len() {
            let step: Vec<u32> = seqs.iter().map(|s| s[t]).collect();
            out.push(trace.step(&lstm, &mut table, &step).to_vec());
        }
        // Reorder to episode-major.
        (0..seqs.len()).flat_map(|b| out.iter().flat_map(move |p| p[b * ACTIONS..(b + 1) * ACTIONS].to_vec())).collect()
    };
    let batched = run(&tokens);
    for (b, seq) in tokens.iter().enumerate() {
        let single = run(std::slice::from_ref(seq));
        assert_eq!(single, batched[b * 15 * ACTIONS..(b + 1) * 15 * ACTIONS], "episode {b}");
    }
    // The frozen single-episode policy gives the same numbers as well.
    let frozen = FrozenLstm::new(lstm.clone());
    let mut memory = vec![0.0; frozen.memory_len()];
    let actions = [ViewAction::NE, ViewAction::SW, ViewAction::SE];
    let observations = [Observation::NULL, Observation(17), Observation::NULL];
    frozen.reset(&mut memory);
    let mut seq = vec![0u32];
    let mut got = vec![frozen.action_probabilities(&memory)];
    for (a, o) in actions.iter().zip(observations) {
        frozen.observe(&mut memory, *a, o);
        seq.push(shape.tokens.token(*a, o));
        got.push(frozen.action_probabilities(&memory));
    }
    let expected = run(&[seq]);
    for (t, p) in got.iter().enumerate() {
        for a in 0..ACTIONS {
            assert_eq!(p[a], expected[t * ACTIONS + a] as f64);
        }
    }
}

#[test]
fn a_reused_trace_gives_what_a_fresh_one_gives() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let shape = LstmShape { tokens: TokenMap::with_radius(1), embedding: 8, hidden: 16 };
    let lstm = Lstm::init(shape, &mut rng);
    let (big, _, _) = random_batch(shape, 40, 12, &mut rng);
    let (small, _, _) = random_batch(shape, 6, 5, &mut rng);
    let run = |trace: &mut Trace, table: &mut InputTable, seqs: &[Vec<u32>]| -> Vec<f32> {
        table.clear();
        trace.start(seqs.len(), shape.hidden);
        let mut out = vec![];
        for t in 0..seqs[0].len() {
            let step: Vec<u32> = seqs.iter().map(|s| s[t]).collect();
            out.extend_from_slice(trace.step(&lstm, table, &step));
        }
        out
    };
    let (mut reused, mut table) = (Trace::default(), InputTable::default());
    run(&mut reused, &mut table, &big);
    let again = run(&mut reused, &mut table, &small);
    let fresh = run(&mut Trace::default(), &mut InputTable::default(), &small);
    assert_eq!(again, fresh);
    assert_eq!(reused.probs.len(), 6 * 5 * ACTIONS);
}
