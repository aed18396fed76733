//! The LSTM sensing policy on libtorch (feature `torch`, host only): the same
//! network as [`crate::lstm`], built from the same flat parameters, with
//! gradients by autograd. It serves as an independent check of the
//! hand-written back-propagation (see `tests/torch_parity.rs`) and as the
//! gradient backend of `imas2 plan --backend torch`.
//!
//! Install libtorch with `scripts/setup-libtorch.sh`; `.cargo/config.toml`
//! points `LIBTORCH` at it and `build.rs` adds an rpath.

use tch::{Device, Kind, Tensor};

use crate::lstm::{Lstm, LstmShape, ACTIONS};

/// An LSTM whose parameters are libtorch tensors.
pub struct TorchLstm {
    shape: LstmShape,
    params: Vec<Tensor>,
    device: Device,
}

impl TorchLstm {
    /// Copies `lstm`'s parameters to `device`, with gradients enabled.
    pub fn from_native(lstm: &Lstm, device: Device) -> TorchLstm {
        let shape = lstm.shape();
        let params = shape
            .tensors()
            .into_iter()
            .map(|(_, dims, range)| {
                let dims: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
                Tensor::from_slice(&lstm.parameters()[range]).reshape(dims.as_slice()).to_device(device).set_requires_grad(true)
            })
            .collect();
        TorchLstm { shape, params, device }
    }

    /// `log π(a_t | history)` for a batch: `tokens` and `actions` are
    /// step-major (`t · batch + b`); returns a `[steps, batch]` tensor.
    pub fn log_probs(&self, tokens: &[u32], actions: &[u8], batch: usize) -> Tensor {
        let steps = tokens.len() / batch;
        let [emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out] = &self.params[..] else { unreachable!("seven tensors") };
        let hd = self.shape.hidden as i64;
        let opts = (Kind::Float, self.device);
        let mut h = Tensor::zeros([batch as i64, hd], opts);
        let mut c = Tensor::zeros([batch as i64, hd], opts);
        let mut out = Vec::with_capacity(steps);
        for t in 0..steps {
            let tok: Vec<i64> = tokens[t * batch..(t + 1) * batch].iter().map(|&x| x as i64).collect();
            let x = emb.index_select(0, &Tensor::from_slice(&tok).to_device(self.device));
            let gates = x.matmul(&w_ih.tr()) + b_ih + h.matmul(&w_hh.tr()) + b_hh;
            let g = gates.chunk(4, 1);
            let (i, f, cand, o) = (g[0].sigmoid(), g[1].sigmoid(), g[2].tanh(), g[3].sigmoid());
            c = f * &c + i * cand;
            h = o * c.tanh();
            let logp = (h.matmul(&w_out.tr()) + b_out).log_softmax(-1, Kind::Float);
            let a: Vec<i64> = actions[t * batch..(t + 1) * batch].iter().map(|&x| x as i64).collect();
            out.push(logp.gather(1, &Tensor::from_slice(&a).to_device(self.device).unsqueeze(1), false).squeeze_dim(1));
        }
        Tensor::stack(&out, 0)
    }

    /// `(log-probabilities, ∇J)` for `J = Σ_b w_b Σ_t log π(a_t^b)`, the
    /// gradient in the native flat parameter layout.
    pub fn gradient(&mut self, tokens: &[u32], actions: &[u8], batch: usize, weights: &[f32]) -> (Vec<f32>, Vec<f32>) {
        for p in &mut self.params {
            let _ = p.grad().f_zero_();
        }
        let lp = self.log_probs(tokens, actions, batch);
        let w = Tensor::from_slice(weights).to_device(self.device).unsqueeze(0);
        let j = (&lp * w).sum(Kind::Float);
        j.backward();
        let logp: Vec<f32> = Vec::<f32>::try_from(lp.detach().to_device(Device::Cpu).flatten(0, -1)).unwrap_or_default();
        let mut grad = Vec::with_capacity(self.shape.parameter_count());
        for p in &self.params {
            grad.extend(Vec::<f32>::try_from(p.grad().to_device(Device::Cpu).flatten(0, -1)).unwrap_or_default());
        }
        debug_assert_eq!(ACTIONS, 4);
        (logp, grad)
    }
}

/// `(log-probabilities, ∇J)` for a native [`Rollout`](crate::train::Rollout)
/// of `lstm`, rebuilt from its recorded actions and observations.
pub fn rollout_gradient(lstm: &Lstm, rollout: &crate::train::Rollout, observations: usize, weights: &[f32], device: Device) -> (Vec<f32>, Vec<f32>) {
    let batch = rollout.trace.batch;
    let steps = rollout.trace.steps;
    let mut tokens = vec![crate::lstm::START_TOKEN; batch];
    for t in 1..steps {
        for b in 0..batch {
            let i = (t - 1) * batch + b;
            tokens.push(crate::lstm::token(rollout.actions[i], rollout.observations[i], observations));
        }
    }
    let actions: Vec<u8> = rollout.actions.iter().map(|a| a.index() as u8).collect();
    TorchLstm::from_native(lstm, device).gradient(&tokens, &actions, batch, weights)
}
