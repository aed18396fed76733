//! The LSTM sensing policy and its batched forward and backward passes.
//!
//! Architecture (as the paper's authors use it, and laid out exactly like
//! PyTorch's `nn.Embedding → nn.LSTM(1 layer) → nn.Linear` so weights move
//! between the two): embedding of the sensor's own observation–action token,
//! one LSTM layer, a linear head over the 4 view actions, softmax.
//!
//! Tokens: `0` is the start token; the step after choosing action `a` and
//! observing `o` feeds token `1 + e`, where `e` is the entry of `(a, o)` in a
//! controller blob's class table ([`shared::blob::class_entry`]): per view, the
//! null observation and the cells of that view's quadrant. So a network's
//! vocabulary is what its sensor can see, `1 + 4 · (1 + (r + 1)²)` tokens, on
//! any grid ([`TokenMap`]); a distilled controller's classes are indexed by
//! the same numbers. At step `t` the policy has consumed tokens `0..=t` and
//! its output is `π(a_t | o_{0:t−1}, a_{0:t−1})`.
//!
//! A key design decision made here is that the embedding and the LSTM's input
//! weights are only ever used through their product: each distinct token met
//! in a batch is projected once (`W_ih · emb[token] + b_ih + b_hh`) into an
//! [`InputTable`], and the backward pass accumulates gradients per distinct
//! token. A batch of 100 episodes × 15 steps holds far fewer distinct tokens
//! than 1,500, so this removes most of the input-side work. The recurrent
//! product `h · W_hhᵀ` is one matrix product per step for the whole batch (`gemm`); one
//! episode and a batch of many give bit-identical results, which the tests
//! check, so single-episode evaluation and batched training agree exactly.
//!
//! The crate's view of this module: [`Lstm`] (shape and parameters) here,
//! the batched forward pass ([`Lstm::step`], [`InputTable`], [`Trace`]) in
//! `forward`, back-propagation through time ([`Lstm::backward`]) in
//! `backward`, and [`FrozenLstm`], a trained network as a
//! [`SensingPolicy`](crate::policy::SensingPolicy), in `frozen`.

mod backward;
mod forward;
mod frozen;
mod gemm;

use rand::Rng;
use serde::{Deserialize, Serialize};
use shared::blob::{class_entry, symbols_per_view, SensorPose};
use shared::model::Model;
use shared::{Observation, ViewAction};

pub use backward::BackwardWork;
pub use forward::{InputTable, Trace};
pub use frozen::FrozenLstm;

/// Number of actions.
pub const ACTIONS: usize = ViewAction::COUNT;
/// The token fed before the first observation.
pub const START_TOKEN: u32 = 0;

/// How one sensor's (view, observation) pairs become tokens: the sensor's cell, the grid and the radius
/// of its views.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TokenMap {
    /// The sensor's cell, x (east).
    pub cell_x: u16,
    /// The sensor's cell, y (south).
    pub cell_y: u16,
    /// Grid width.
    pub grid_width: u16,
    /// Grid height.
    pub grid_height: u16,
    /// Chebyshev radius of the sensor's quadrant views.
    pub view_radius: u16,
}

impl TokenMap {
    /// The map of the sensor at model position `sensor`.
    pub fn of(model: &Model, sensor: usize) -> TokenMap {
        let s = &model.sensors()[sensor];
        TokenMap { cell_x: s.cell.0, cell_y: s.cell.1, grid_width: model.width(), grid_height: model.height(), view_radius: s.radius }
    }

    /// A map whose vocabulary has `1 + 4 · (1 + (r + 1)²)` tokens, for tests of the network alone: a sensor
    /// at the corner of a grid large enough for every quadrant cell.
    pub fn with_radius(view_radius: u16) -> TokenMap {
        let side = 2 * view_radius + 1;
        TokenMap { cell_x: view_radius, cell_y: view_radius, grid_width: side, grid_height: side, view_radius }
    }

    /// Number of tokens after the start token.
    pub fn observation_tokens(&self) -> usize {
        ACTIONS * symbols_per_view(self.view_radius)
    }

    /// The token fed after choosing `action` and observing `observation`.
    ///
    /// # Panics
    /// If `observation` is off the grid or outside the view `action` (the model gives it probability zero,
    /// and a filter refuses it).
    pub fn token(&self, action: ViewAction, observation: Observation) -> u32 {
        let pose = SensorPose { cell_x: self.cell_x, cell_y: self.cell_y, grid_width: self.grid_width, grid_height: self.grid_height, cell_size_mm: 1, heading_mrad: 0 };
        match class_entry(&pose, self.view_radius, action, observation) {
            Ok(e) => 1 + e as u32,
            Err(e) => panic!("observation {} with view {action} of the sensor at ({}, {}): {e:?}", observation.0, self.cell_x, self.cell_y),
        }
    }
}

/// Sizes of an LSTM policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LstmShape {
    /// The sensor's tokens.
    pub tokens: TokenMap,
    /// Embedding width.
    pub embedding: usize,
    /// Hidden (and cell) width.
    pub hidden: usize,
}

/// Where each parameter tensor sits in the flat parameter vector.
#[derive(Clone, Copy, Debug)]
struct Offsets {
    w_ih: usize,
    w_hh: usize,
    b_ih: usize,
    b_hh: usize,
    w_out: usize,
    b_out: usize,
    total: usize,
}

impl LstmShape {
    /// Number of distinct tokens.
    pub fn vocabulary(&self) -> usize {
        1 + self.tokens.observation_tokens()
    }

    fn offsets(&self) -> Offsets {
        let (v, e, h) = (self.vocabulary(), self.embedding, self.hidden);
        let w_ih = v * e;
        let w_hh = w_ih + 4 * h * e;
        let b_ih = w_hh + 4 * h * h;
        let b_hh = b_ih + 4 * h;
        let w_out = b_hh + 4 * h;
        let b_out = w_out + ACTIONS * h;
        Offsets { w_ih, w_hh, b_ih, b_hh, w_out, b_out, total: b_out + ACTIONS }
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.offsets().total
    }

    /// The tensors in PyTorch naming and shape, with their ranges in the flat vector.
    pub fn tensors(&self) -> Vec<(&'static str, Vec<usize>, std::ops::Range<usize>)> {
        let o = self.offsets();
        let (v, e, h) = (self.vocabulary(), self.embedding, self.hidden);
        vec![
            ("embedding.weight", vec![v, e], 0..o.w_ih),
            ("lstm.weight_ih_l0", vec![4 * h, e], o.w_ih..o.w_hh),
            ("lstm.weight_hh_l0", vec![4 * h, h], o.w_hh..o.b_ih),
            ("lstm.bias_ih_l0", vec![4 * h], o.b_ih..o.b_hh),
            ("lstm.bias_hh_l0", vec![4 * h], o.b_hh..o.w_out),
            ("head.weight", vec![ACTIONS, h], o.w_out..o.b_out),
            ("head.bias", vec![ACTIONS], o.b_out..o.total),
        ]
    }
}

/// An LSTM sensing policy: a shape and a flat parameter vector.
///
/// Invariant: `w_hh_transposed`, once made, is `W_hh`ᵀ of `params` as they are now (every change of
/// `params` goes through [`parameters_mut`](Self::parameters_mut), which forgets it).
#[derive(Clone, Debug, PartialEq)]
pub struct Lstm {
    shape: LstmShape,
    offsets: Offsets,
    params: Vec<f32>,
    w_hh_transposed: Derived,
}

/// A value derived from the parameters, made on first use; no part of the network's identity, so every
/// two compare equal.
#[derive(Clone, Default)]
struct Derived(std::sync::OnceLock<Vec<f32>>);

impl PartialEq for Derived {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for Derived {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.get().is_some() { "made" } else { "not made" })
    }
}

impl PartialEq for Offsets {
    fn eq(&self, other: &Self) -> bool {
        self.total == other.total
    }
}

impl Lstm {
    /// PyTorch's default initialisation: embedding `N(0, 1)`, every LSTM and
    /// head weight and bias `U(−1/√hidden, 1/√hidden)`.
    pub fn init<R: Rng>(shape: LstmShape, rng: &mut R) -> Lstm {
        let offsets = shape.offsets();
        let mut params = vec![0.0f32; offsets.total];
        let k = 1.0 / (shape.hidden as f32).sqrt();
        for (i, p) in params.iter_mut().enumerate() {
            *p = if i < offsets.w_ih {
                // Box–Muller.
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
                ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
            } else {
                rng.random_range(-k..k)
            };
        }
        Lstm { shape, offsets, params, w_hh_transposed: Derived::default() }
    }

    /// An LSTM with the given parameters.
    ///
    /// # Errors
    /// When `params` does not have [`LstmShape::parameter_count`] entries.
    pub fn from_parameters(shape: LstmShape, params: Vec<f32>) -> Result<Lstm, String> {
        let offsets = shape.offsets();
        if params.len() != offsets.total {
            return Err(format!("{} parameters given, shape needs {}", params.len(), offsets.total));
        }
        Ok(Lstm { shape, offsets, params, w_hh_transposed: Derived::default() })
    }

    /// Its shape.
    pub fn shape(&self) -> LstmShape {
        self.shape
    }

    /// The flat parameter vector (layout of [`LstmShape::tensors`]).
    pub fn parameters(&self) -> &[f32] {
        &self.params
    }

    /// This network with its action logits multiplied by `factor` (the head's weights and bias scaled,
    /// an inverse temperature): the same most likely view after every history, each distribution sharper
    /// for `factor > 1`.
    pub fn sharpened(&self, factor: f32) -> Lstm {
        let mut sharp = self.clone();
        let (from, to) = (self.offsets.w_out, self.offsets.total);
        sharp.parameters_mut()[from..to].iter_mut().for_each(|p| *p *= factor);
        sharp
    }

    /// Mutable parameters, for the optimiser.
    pub fn parameters_mut(&mut self) -> &mut [f32] {
        self.w_hh_transposed = Derived::default();
        &mut self.params
    }

    /// `W_hh`ᵀ, `hidden × 4·hidden` row-major: the right-hand operand of the forward product.
    fn w_hh_transposed(&self) -> &[f32] {
        self.w_hh_transposed.0.get_or_init(|| {
            let (hd, w) = (self.shape.hidden, self.w_hh());
            let g4 = 4 * hd;
            let mut t = vec![0.0; g4 * hd];
            for (r, row) in w.chunks_exact(hd).enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    t[j * g4 + r] = x;
                }
            }
            t
        })
    }
}

fn grow<T: Copy + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::default());
    }
}
