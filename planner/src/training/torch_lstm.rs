//! The LSTM sensing policy on libtorch (feature `torch`, host only).
//!
//! This module provides the same network as [`crate::training::lstm`], built from the
//! same flat parameters in PyTorch's layout, in three forms:
//! - [`TorchLstm`]: the parameters as tensors, with a single-step cell
//!   (`lstm_cell`) and a whole-batch, whole-horizon log-likelihood through
//!   libtorch's fused LSTM (cuDNN on a GPU), differentiated by autograd;
//! - [`TorchLearner`]: a [`Learner`] that keeps the parameters and Adam's
//!   moments resident on the device for the whole training
//!   (`imas2 plan|baseline … --backend torch [--device cuda]`);
//! - [`TorchPolicy`]: a [`SensingPolicy`], like the native
//!   [`FrozenLstm`](crate::training::lstm::FrozenLstm), for evaluation
//!   (`imas2 evaluate --plan DIR --controllers lstm-torch`).
//!
//! A key design decision made here is that sampling stays on the host:
//! every step's action probabilities come back from the device, and the
//! draws go through [`Draws`], the same code the native backend uses, so the
//! two backends see the same random numbers and differ only in floating-point
//! rounding. Observations are sampled from the model on the host anyway, so
//! one transfer of `batch × 4` floats per step is the price.
//!
//! Install libtorch with `scripts/setup-libtorch.sh`; `.cargo/config.toml`
//! points `LIBTORCH` at it and `build.rs` adds an rpath.

use std::ops::Range;
use std::sync::Mutex;

use anyhow::Context;
use shared::model::Model;
use shared::scenario::Scenario;
use shared::world::{Evaluation, Objective};
use shared::{Observation, ViewAction};
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::training::lstm::{Lstm, LstmShape, ACTIONS, START_TOKEN};
use crate::policy::SensingPolicy;
use crate::policy::team::Participant;
use crate::training::learner::{Direction, Learner};
use crate::training::rollout::{Draws, Record};

/// An LSTM whose parameters are libtorch tensors on one device.
///
/// Invariant: `params` holds the seven tensors of [`LstmShape::tensors`], in
/// that order and shape.
pub struct TorchLstm {
    shape: LstmShape,
    params: Vec<Tensor>,
    device: Device,
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().to_device(Device::Cpu).to_kind(Kind::Float).contiguous().view(-1)).expect("a float tensor converts to Vec<f32>")
}

fn index_tensor(values: impl Iterator<Item = i64>, device: Device) -> Tensor {
    Tensor::from_slice(&values.collect::<Vec<i64>>()).to_device(device)
}

impl TorchLstm {
    /// Copies `lstm`'s parameters to `device`, with gradients enabled.
    pub fn from_native(lstm: &Lstm, device: Device) -> TorchLstm {
        Self::build(lstm, device, |_, t| t.set_requires_grad(true))
    }

    /// Copies `lstm`'s parameters into `store` as its trainable variables.
    fn in_store(lstm: &Lstm, store: &nn::VarStore) -> TorchLstm {
        let root = store.root();
        Self::build(lstm, store.device(), |name, t| root.var_copy(&name.replace('.', "_"), &t))
    }

    fn build(lstm: &Lstm, device: Device, mut make: impl FnMut(&str, Tensor) -> Tensor) -> TorchLstm {
        let shape = lstm.shape();
        let params = shape
            .tensors()
            .into_iter()
            .map(|(name, dims, range)| {
                let dims: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
                make(name, Tensor::from_slice(&lstm.parameters()[range]).reshape(dims.as_slice()).to_device(device))
            })
            .collect();
        TorchLstm { shape, params, device }
    }

    /// The parameters as a native network.
    pub fn to_native(&self) -> Lstm {
        let flat: Vec<f32> = self.params.iter().flat_map(to_vec).collect();
        Lstm::from_parameters(self.shape, flat).expect("the invariant keeps the native layout")
    }

    /// The network's shape.
    pub fn shape(&self) -> LstmShape {
        self.shape
    }

    fn parts(&self) -> [&Tensor; 7] {
        let [emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out] = &self.params[..] else { unreachable!("seven tensors, by the invariant") };
        [emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out]
    }

    /// One step for a batch: `tokens` (`[B]`, int64) and the state `(h, c)`
    /// (`[B, hidden]`) → the next `(h, c)` and the action probabilities `[B, 4]`.
    pub fn cell(&self, tokens: &Tensor, h: &Tensor, c: &Tensor) -> (Tensor, Tensor, Tensor) {
        let [emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out] = self.parts();
        let x = emb.index_select(0, tokens);
        let (h, c) = x.lstm_cell(&[h, c], w_ih, w_hh, Some(b_ih), Some(b_hh));
        let probs = h.linear(w_out, Some(b_out)).softmax(-1, Kind::Float);
        (h, c, probs)
    }

    /// `log π(a_t | history)` for a batch with libtorch's fused LSTM over the
    /// whole horizon: `tokens` and `actions` are step-major (`t · batch + b`);
    /// returns a `[steps, batch]` tensor.
    pub fn log_probs(&self, tokens: &[u32], actions: &[u8], batch: usize) -> Tensor {
        let steps = (tokens.len() / batch) as i64;
        let actions = index_tensor(actions.iter().map(|&x| x as i64), self.device).view([steps, batch as i64, 1]);
        self.log_policy(tokens, batch).gather(2, &actions, false).squeeze_dim(2)
    }

    /// `log π(· | history)` of every view for a batch (`tokens` step-major, as
    /// [`log_probs`](Self::log_probs)): a `[steps, batch, 4]` tensor.
    pub fn log_policy(&self, tokens: &[u32], batch: usize) -> Tensor {
        let steps = (tokens.len() / batch) as i64;
        let [emb, w_ih, w_hh, b_ih, b_hh, w_out, b_out] = self.parts();
        let (b, hd) = (batch as i64, self.shape.hidden as i64);
        let tokens = index_tensor(tokens.iter().map(|&x| x as i64), self.device);
        let x = emb.index_select(0, &tokens).view([steps, b, self.shape.embedding as i64]);
        let zeros = Tensor::zeros([1, b, hd], (Kind::Float, self.device));
        let (out, _, _) = x.lstm(&[&zeros, &zeros], &[w_ih, w_hh, b_ih, b_hh], true, 1, 0.0, true, false, false);
        out.linear(w_out, Some(b_out)).log_softmax(-1, Kind::Float)
    }

    /// `(log-probabilities, ∇J)` for `J = Σ_b w_b Σ_t log π(a_t^b)`, both in
    /// the native layouts (step-major; flat parameters).
    pub fn gradient(&mut self, tokens: &[u32], actions: &[u8], batch: usize, weights: &[f32]) -> (Vec<f32>, Vec<f32>) {
        for p in &mut self.params {
            let _ = p.grad().f_zero_();
        }
        let lp = self.log_probs(tokens, actions, batch);
        let w = Tensor::from_slice(weights).to_device(self.device).unsqueeze(0);
        (&lp * w).sum(Kind::Float).backward();
        let grad = self.params.iter().flat_map(|p| to_vec(&p.grad())).collect();
        (to_vec(&lp), grad)
    }
}

/// Actions of a record as the class indices the log-likelihood gathers.
fn action_indices(record: &Record) -> Vec<u8> {
    record.actions.iter().map(|a| a.index() as u8).collect()
}

/// A [`Learner`] on libtorch: parameters and Adam state (libtorch's own Adam,
/// PyTorch's defaults, as the native one) stay on the device between
/// iterations; only tokens, actions, weights and the per-step probabilities
/// cross.
pub struct TorchLearner {
    // Owns the variables `net` and `optimizer` refer to.
    _store: nn::VarStore,
    net: TorchLstm,
    optimizer: nn::Optimizer,
    draws: Draws,
    record: Record,
}

impl TorchLearner {
    /// Starts from `lstm` on `device`.
    ///
    /// # Panics
    /// If libtorch cannot allocate on `device` (e.g. no CUDA device; callers
    /// check with [`Backend::check`](crate::training::config::Backend::check)).
    pub fn new(lstm: &Lstm, learning_rate: f32, device: Device) -> TorchLearner {
        let store = nn::VarStore::new(device);
        let net = TorchLstm::in_store(lstm, &store);
        let optimizer = nn::Adam::default().build(&store, learning_rate as f64).expect("Adam over the store's variables");
        TorchLearner { _store: store, net, optimizer, draws: Draws::default(), record: Record::default() }
    }
}

impl Learner for TorchLearner {
    fn act(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, state: &dyn Fn(usize, usize) -> usize) {
        let _no_grad = tch::no_grad_guard();
        self.draws.start(model, sensor, seed, episodes, &mut self.record);
        let zeros = Tensor::zeros([self.record.batch as i64, self.net.shape.hidden as i64], (Kind::Float, self.net.device));
        let (mut h, mut c) = (zeros.shallow_clone(), zeros);
        for t in 0..model.horizon() {
            let tokens = index_tensor(self.draws.tokens().iter().map(|&x| x as i64), self.net.device);
            let (h2, c2, probs) = self.net.cell(&tokens, &h, &c);
            (h, c) = (h2, c2);
            self.draws.step(model, t, &to_vec(&probs), state, &mut self.record);
        }
    }

    fn record(&self) -> &Record {
        &self.record
    }

    fn replay(&mut self, record: &Record) {
        // `descend` recomputes the log-likelihood of `self.record` by autograd.
        self.record.clone_from(record);
    }

    fn descend(&mut self, direction: &Direction) {
        let tokens = self.record.tokens(&self.net.shape.tokens);
        let batch = self.record.batch;
        let steps = (direction.sampled.len() / batch) as i64;
        let all = self.net.log_policy(&tokens, batch);
        let actions = index_tensor(action_indices(&self.record).iter().map(|&x| x as i64), self.net.device).view([steps, batch as i64, 1]);
        let lp = all.gather(2, &actions, false).squeeze_dim(2);
        let tensor = |v: &[f64], shape: &[i64]| Tensor::from_slice(&v.iter().map(|&x| x as f32).collect::<Vec<f32>>()).to_device(self.net.device).view(shape);
        let mut objective = (lp * tensor(&direction.sampled, &[steps, batch as i64])).sum(Kind::Float);
        if !direction.views.is_empty() {
            objective = objective + (all.exp() * tensor(&direction.views, &[steps, batch as i64, ACTIONS as i64])).sum(Kind::Float);
        }
        self.optimizer.backward_step(&objective);
    }

    fn network(&self) -> Lstm {
        self.net.to_native()
    }
}

/// A trained LSTM acting through libtorch, one step at a time, on the CPU:
/// the [`SensingPolicy`] counterpart of [`FrozenLstm`](crate::training::lstm::FrozenLstm),
/// with the same per-episode memory layout (`h`, `c`, action probabilities).
///
/// libtorch tensors are not `Sync`, so calls are serialised by a lock: this
/// policy is a check of the native one, not a fast path.
pub struct TorchPolicy {
    net: Mutex<TorchLstm>,
    shape: LstmShape,
}

impl TorchPolicy {
    /// `lstm`'s parameters on the CPU, without gradients.
    pub fn new(lstm: &Lstm) -> TorchPolicy {
        let net = TorchLstm::build(lstm, Device::Cpu, |_, t| t);
        TorchPolicy { shape: net.shape, net: Mutex::new(net) }
    }

    fn advance(&self, memory: &mut [f32], token: u32) {
        let hd = self.shape.hidden;
        let net = self.net.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let _no_grad = tch::no_grad_guard();
        let h = Tensor::from_slice(&memory[..hd]).view([1, hd as i64]);
        let c = Tensor::from_slice(&memory[hd..2 * hd]).view([1, hd as i64]);
        let (h, c, probs) = net.cell(&Tensor::from_slice(&[token as i64]), &h, &c);
        memory[..hd].copy_from_slice(&to_vec(&h));
        memory[hd..2 * hd].copy_from_slice(&to_vec(&c));
        memory[2 * hd..].copy_from_slice(&to_vec(&probs));
    }
}

impl SensingPolicy for TorchPolicy {
    fn describe(&self) -> String {
        format!("lstm-torch(hidden {})", self.shape.hidden)
    }
    fn memory_len(&self) -> usize {
        2 * self.shape.hidden + ACTIONS
    }
    fn reset(&self, memory: &mut [f32]) {
        memory.fill(0.0);
        self.advance(memory, START_TOKEN);
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ACTIONS] {
        let p = &memory[2 * self.shape.hidden..];
        [p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64]
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.advance(memory, self.shape.tokens.token(action, observation));
    }
}

/// [`crate::selection::plan::evaluate_plan`] with every LSTM stepped through
/// [`TorchPolicy`] and the general episode sampler
/// ([`crate::evaluation::evaluate`]) instead of the native batched rollout: the
/// same episodes, so the two agree up to rounding.
pub fn evaluate_plan(scenario: &Scenario, policies: &[(u32, Lstm)], objective: Objective, samples: usize, seed: u64) -> anyhow::Result<Evaluation> {
    let model = Model::new(scenario)?;
    let nets: Vec<(usize, TorchPolicy)> = policies
        .iter()
        .map(|(id, l)| Ok((model.sensor_index(*id).with_context(|| format!("the scenario has no sensor {id}"))?, TorchPolicy::new(l))))
        .collect::<anyhow::Result<_>>()?;
    let participants: Vec<Participant<'_>> = nets.iter().map(|(sensor, policy)| Participant { sensor: *sensor, policy }).collect();
    Ok(crate::evaluation::evaluate(&model, &participants, objective, samples, seed)?)
}

/// Loads libtorch's CUDA library into the process, once.
///
/// The linker drops `libtorch_cuda.so` from binaries that call none of its
/// symbols directly, and libtorch then reports no CUDA device. Linking it
/// unconditionally instead would stop every binary from starting on machines
/// without the CUDA libraries, which the default `setup-libtorch.sh` does not
/// install. So `--device cuda` loads it here, and a missing library becomes
/// an error that names it.
pub fn load_cuda() -> Result<(), String> {
    static LOADED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    LOADED
        .get_or_init(|| {
            let dir = option_env!("IMAS2_LIBTORCH_LIB").ok_or("this build did not record where libtorch is (LIBTORCH unset at build time)")?;
            let path = std::path::Path::new(dir).join("libtorch_cuda.so");
            use libloading::os::unix::{Library, RTLD_GLOBAL, RTLD_NOW};
            // SAFETY: libtorch_cuda.so's initialisers only register CUDA kernels and hooks with the
            // libtorch already loaded; it stays loaded for the life of the process (the handle is leaked).
            match unsafe { Library::open(Some(&path), RTLD_NOW | RTLD_GLOBAL) } {
                Ok(library) => {
                    std::mem::forget(library);
                    Ok(())
                }
                Err(e) => Err(format!("cannot load {}: {e}; install the CUDA libraries with `bash scripts/setup-libtorch.sh --cuda`", path.display())),
            }
        })
        .clone()
}
