//! A sensing policy under training, behind one trait for every backend, and
//! the native implementation (hand-written BPTT and Adam).

use std::ops::Range;

use shared::model::Model;

use crate::training::adam::{Adam, AdamState};
use crate::training::lstm::{BackwardWork, Lstm, ACTIONS};
use crate::training::rollout::{Record, Rollout};

/// A sensing policy under training, in one [`Backend`](crate::training::config::Backend).
///
/// Each iteration, [`act`](Self::act) runs the policy in a batch of
/// episodes, then [`descend`](Self::descend) takes one Adam step along
/// `∇ Σ_b w_b Σ_t log π(a_t^b | history)` over that batch, which with the
/// weights of the [`Estimator`](crate::training::config::Estimator) is the estimate of `∇ H(Z | Y)`. Both backends
/// draw through [`Draws`](crate::training::rollout::Draws) and use Adam with PyTorch's defaults, so they
/// differ only in floating-point rounding.
pub trait Learner {
    /// Runs the policy as model sensor `sensor` in `episodes` of `seed`,
    /// the robot being in `state(b, t)` at step `t` of batch episode `b`.
    fn act(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, state: &dyn Fn(usize, usize) -> usize);
    /// Feeds the policy the histories of `record` instead of acting (teacher
    /// forcing), so that [`descend`](Self::descend) follows `∇ log π` of the
    /// recorded actions: supervised imitation of whoever made the record.
    fn replay(&mut self, record: &Record);
    /// What the last [`act`](Self::act) or [`replay`](Self::replay) recorded.
    fn record(&self) -> &Record;
    /// One optimiser step on the last batch along [`Direction`]'s gradient.
    fn descend(&mut self, direction: &Direction);
    /// The current parameters as a native network.
    fn network(&self) -> Lstm;
    /// The network and the native rollout of the last [`act`](Self::act) or [`replay`](Self::replay),
    /// when this backend keeps them (`None`: the caller makes its own from [`network`](Self::network)).
    fn native_rollout(&self) -> Option<(&Lstm, &Rollout)> {
        None
    }
    /// The optimiser's state, for a training to go on in another process (`None`: this backend cannot
    /// hand it over).
    fn optimiser_state(&self) -> Option<AdamState> {
        None
    }
    /// Goes on from an optimiser state of [`optimiser_state`](Self::optimiser_state) (with the network
    /// the learner was made from); refused when this backend cannot or the state does not fit.
    fn restore_optimiser(&mut self, state: AdamState) -> Result<(), String> {
        let _ = state;
        Err("this backend cannot take an optimiser state over".into())
    }
    /// Frees what only an iteration needs (the batch's forward trace and back-propagation buffers), for a
    /// learner that waits while others train; the next [`act`](Self::act) allocates it again.
    fn release_buffers(&mut self) {}
}

/// What a [`Learner::descend`] step descends along, for a batch of `M` episodes over `T` steps:
/// `∇ Σ_{t,b} (sampled[t·M + b] · log π(a_t^b | h_t^b) + Σ_a views[(t·M + b)·4 + a] · π(a | h_t^b))`,
/// where `a_t^b` is the action the batch took. The second sum is an estimator's exact term over every
/// view; `views` is empty when it has none.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Direction {
    /// One weight per step and episode, step-major.
    pub sampled: Vec<f64>,
    /// Empty, or one weight per step, episode and view (`T · M · 4`), step-major.
    pub views: Vec<f64>,
}

impl Direction {
    /// Only the sampled actions' terms.
    pub fn sampled(sampled: Vec<f64>) -> Direction {
        Direction { sampled, views: Vec::new() }
    }
}

/// The hand-written BPTT of [`crate::training::lstm`].
pub struct NativeLearner {
    lstm: Lstm,
    adam: Adam,
    rollout: Rollout,
    work: BackwardWork,
    grad: Vec<f32>,
    dlogits: Vec<f32>,
}

impl Learner for NativeLearner {
    fn release_buffers(&mut self) {
        self.rollout = Rollout::default();
        self.work = BackwardWork::default();
        self.dlogits = Vec::new();
    }
    fn act(&mut self, model: &Model, sensor: usize, seed: u64, episodes: Range<u64>, state: &dyn Fn(usize, usize) -> usize) {
        self.rollout.run(model, &self.lstm, sensor, seed, episodes, state);
    }
    fn replay(&mut self, record: &Record) {
        self.rollout.replay(&self.lstm, record);
    }
    fn record(&self) -> &Record {
        &self.rollout.record
    }
    fn descend(&mut self, direction: &Direction) {
        self.gradient(direction);
        self.adam.step(self.lstm.parameters_mut(), &self.grad);
    }
    fn network(&self) -> Lstm {
        self.lstm.clone()
    }
    fn native_rollout(&self) -> Option<(&Lstm, &Rollout)> {
        Some((&self.lstm, &self.rollout))
    }
    fn optimiser_state(&self) -> Option<AdamState> {
        Some(self.adam.state())
    }
    fn restore_optimiser(&mut self, state: AdamState) -> Result<(), String> {
        self.adam.restore(state)
    }
}

impl NativeLearner {
    /// A learner for `lstm` with Adam at `learning_rate`.
    pub fn new(lstm: Lstm, learning_rate: f32) -> NativeLearner {
        let n = lstm.parameters().len();
        NativeLearner { adam: Adam::new(n, learning_rate), lstm, rollout: Rollout::default(), work: BackwardWork::default(), grad: vec![0.0; n], dlogits: Vec::new() }
    }

    /// [`Direction`]'s gradient on the last batch, in the parameters' layout, without an optimiser step
    /// (what [`Learner::descend`] descends along).
    pub fn gradient(&mut self, direction: &Direction) -> &[f32] {
        dlogits(&self.rollout, direction, &mut self.dlogits);
        self.grad.fill(0.0);
        self.lstm.backward(&self.rollout.trace, &self.rollout.table, &self.dlogits, &mut self.grad, &mut self.work);
        &self.grad
    }
}

/// `∂J/∂logits` of [`Direction`]'s `J`, step-major: `w (onehot(a) − π)` for the sampled action's term,
/// plus `π ⊙ (v − π·v)` for the exact term over the views.
fn dlogits(rollout: &Rollout, direction: &Direction, out: &mut Vec<f32>) {
    out.clear();
    out.resize(rollout.trace.probs.len(), 0.0);
    let views = &direction.views;
    assert!(views.is_empty() || views.len() == out.len(), "{} view weights for {} probabilities", views.len(), out.len());
    for (i, (&a, p)) in rollout.record.actions.iter().zip(rollout.trace.probs.chunks_exact(ACTIONS)).enumerate() {
        let wb = direction.sampled[i] as f32;
        for k in 0..ACTIONS {
            let onehot = if k == a.index() { 1.0 } else { 0.0 };
            out[i * ACTIONS + k] = wb * (onehot - p[k]);
        }
        if !views.is_empty() {
            let v = &views[i * ACTIONS..(i + 1) * ACTIONS];
            let mean: f64 = (0..ACTIONS).map(|k| p[k] as f64 * v[k]).sum();
            for k in 0..ACTIONS {
                out[i * ACTIONS + k] += (p[k] as f64 * (v[k] - mean)) as f32;
            }
        }
    }
}
