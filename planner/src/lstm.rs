//! The LSTM sensing policy and its batched forward and backward passes.
//!
//! Architecture (as the paper's authors use it, and laid out exactly like
//! PyTorch's `nn.Embedding → nn.LSTM(1 layer) → nn.Linear` so weights move
//! between the two): embedding of the sensor's own observation–action token,
//! one LSTM layer, a linear head over the 4 view actions, softmax.
//!
//! Tokens: `0` is the start token; the step after choosing action `a` and
//! observing `o` feeds token `1 + a · n_obs + o`, where `n_obs` is the
//! scenario's observation alphabet size. The start token is distinct from
//! every observation. At step `t` the policy has consumed tokens `0..=t` and
//! its output is `π(a_t | o_{0:t−1}, a_{0:t−1})`.
//!
//! A key design decision made here is that the embedding and the LSTM's input
//! weights are only ever used through their product: each distinct token met
//! in a batch is projected once (`W_ih · emb[token] + b_ih + b_hh`) into an
//! [`InputTable`], and the backward pass accumulates gradients per distinct
//! token. A batch of 100 episodes × 15 steps holds far fewer distinct tokens
//! than 1,500, so this removes most of the input-side work. The recurrent
//! product `h · W_hhᵀ` is one `sgemm` per step for the whole batch; one
//! episode and a batch of many give bit-identical results, which the tests
//! check, so single-episode evaluation and batched training agree exactly.

use rand::Rng;
use serde::{Deserialize, Serialize};
use shared::{Observation, ViewAction};

use crate::fastmath;

/// Number of actions.
pub const ACTIONS: usize = ViewAction::COUNT;
/// The token fed before the first observation.
pub const START_TOKEN: u32 = 0;

/// Sizes of an LSTM policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LstmShape {
    /// Observation alphabet size of the scenario (`width · height + 1`).
    pub observations: usize,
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
        1 + ACTIONS * self.observations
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

/// The token fed after choosing `action` and observing `observation`.
pub fn token(action: ViewAction, observation: Observation, observations: usize) -> u32 {
    1 + (action.index() * observations) as u32 + observation.0 as u32
}

/// An LSTM sensing policy: a shape and a flat parameter vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Lstm {
    shape: LstmShape,
    offsets: Offsets,
    params: Vec<f32>,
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
        Lstm { shape, offsets, params }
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
        Ok(Lstm { shape, offsets, params })
    }

    /// Its shape.
    pub fn shape(&self) -> LstmShape {
        self.shape
    }

    /// The flat parameter vector (layout of [`LstmShape::tensors`]).
    pub fn parameters(&self) -> &[f32] {
        &self.params
    }

    /// Mutable parameters, for the optimiser.
    pub fn parameters_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn w_hh(&self) -> &[f32] {
        &self.params[self.offsets.w_hh..self.offsets.b_ih]
    }

    /// One time step for a batch of `B` episodes.
    ///
    /// `rows` has `B` entries: each episode's input token as a row of `table`
    /// (see [`InputTable::rows_for`]); `h_prev`, `c_prev`, `h`, `c`, `tanh_c`
    /// are `B × hidden`, `gates` is `B × 4·hidden` (receives the activations
    /// `i, f, g, o`), `probs` is `B × 4`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        table: &InputTable,
        rows: &[u32],
        h_prev: &[f32],
        c_prev: &[f32],
        h: &mut [f32],
        c: &mut [f32],
        gates: &mut [f32],
        tanh_c: &mut [f32],
        probs: &mut [f32],
    ) {
        let b = rows.len();
        let hd = self.shape.hidden;
        let g4 = 4 * hd;
        // gates = h_prev · W_hhᵀ
        unsafe {
            matrixmultiply::sgemm(
                b,
                hd,
                g4,
                1.0,
                h_prev.as_ptr(),
                hd as isize,
                1,
                self.w_hh().as_ptr(),
                1,
                hd as isize,
                0.0,
                gates.as_mut_ptr(),
                g4 as isize,
                1,
            );
        }
        let cells = Cells { table, rows, c_prev, c, h, gates, tanh_c, probs };
        // The pointwise work dominates once the GEMM is done; compile it a
        // second time for AVX2 and pick at run time. Without FMA contraction
        // both versions round identically.
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { self.cells_avx2(cells) };
            return;
        }
        self.cells(cells);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn cells_avx2(&self, cells: Cells<'_>) {
        self.cells(cells)
    }

    /// Adds each episode's input row to its gates, applies the gate
    /// non-linearities, updates the cell and hidden state, and runs the head.
    #[inline(always)]
    fn cells(&self, x: Cells<'_>) {
        let hd = self.shape.hidden;
        let g4 = 4 * hd;
        for (k, &row) in x.rows.iter().enumerate() {
            let row = row as usize;
            let input = &x.table.rows[row * g4..(row + 1) * g4];
            let gk = &mut x.gates[k * g4..(k + 1) * g4];
            for (g, i) in gk.iter_mut().zip(input) {
                *g += i;
            }
            let (ifg, o) = gk.split_at_mut(3 * hd);
            let (i_f, g) = ifg.split_at_mut(2 * hd);
            i_f.iter_mut().for_each(|v| *v = fastmath::sigmoid(*v));
            g.iter_mut().for_each(|v| *v = fastmath::tanh(*v));
            o.iter_mut().for_each(|v| *v = fastmath::sigmoid(*v));
            let (ig, fg) = (&i_f[..hd], &i_f[hd..]);
            let cp = &x.c_prev[k * hd..(k + 1) * hd];
            let ck = &mut x.c[k * hd..(k + 1) * hd];
            let tk = &mut x.tanh_c[k * hd..(k + 1) * hd];
            let hk = &mut x.h[k * hd..(k + 1) * hd];
            for j in 0..hd {
                ck[j] = fg[j] * cp[j] + ig[j] * g[j];
                tk[j] = fastmath::tanh(ck[j]);
                hk[j] = o[j] * tk[j];
            }
            self.head(hk, &mut x.probs[k * ACTIONS..(k + 1) * ACTIONS]);
        }
    }

    /// `softmax(W_out · h + b_out)`.
    #[inline(always)]
    fn head(&self, h: &[f32], probs: &mut [f32]) {
        let w = &self.params[self.offsets.w_out..self.offsets.b_out];
        let bias = &self.params[self.offsets.b_out..self.offsets.total];
        let hd = self.shape.hidden;
        let mut logits = [0.0f32; ACTIONS];
        for a in 0..ACTIONS {
            let row = &w[a * hd..(a + 1) * hd];
            logits[a] = bias[a] + fastmath::dot(row, h);
        }
        let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let mut total = 0.0;
        for (p, l) in probs.iter_mut().zip(logits) {
            *p = fastmath::exp(l - max);
            total += *p;
        }
        probs.iter_mut().for_each(|p| *p /= total);
    }

    /// Gradient of `J = Σ_b Σ_t dlogits-weighted log-probabilities` given the
    /// recorded forward pass: accumulates into `grad` (same layout as the
    /// parameters). `dlogits` holds, per step and episode, `∂J/∂logits`.
    pub fn backward(&self, trace: &Trace, table: &InputTable, dlogits: &[f32], grad: &mut [f32], work: &mut BackwardWork) {
        let (b, hd, steps) = (trace.batch, self.shape.hidden, trace.steps);
        let g4 = 4 * hd;
        let o = self.offsets;
        work.dh.clear();
        work.dh.resize(b * hd, 0.0);
        work.dc.clear();
        work.dc.resize(b * hd, 0.0);
        work.dpre.resize(b * g4, 0.0);
        work.dtable.clear();
        work.dtable.resize(table.tokens.len() * g4, 0.0);
        let w_out = &self.params[o.w_out..o.b_out];
        for t in (0..steps).rev() {
            let h_t = trace.h(t + 1);
            let h_prev = trace.h(t);
            let c_prev = trace.c(t);
            let dl = &dlogits[t * b * ACTIONS..(t + 1) * b * ACTIONS];
            {
                let (g_wout, rest) = grad[o.w_out..o.total].split_at_mut(ACTIONS * hd);
                for k in 0..b {
                    let dlk = &dl[k * ACTIONS..(k + 1) * ACTIONS];
                    let hk = &h_t[k * hd..(k + 1) * hd];
                    let dhk = &mut work.dh[k * hd..(k + 1) * hd];
                    for a in 0..ACTIONS {
                        let d = dlk[a];
                        if d == 0.0 {
                            continue;
                        }
                        rest[a] += d;
                        let wrow = &w_out[a * hd..(a + 1) * hd];
                        let grow = &mut g_wout[a * hd..(a + 1) * hd];
                        for j in 0..hd {
                            dhk[j] += d * wrow[j];
                            grow[j] += d * hk[j];
                        }
                    }
                }
            }
            let gates = &trace.gates[t * b * g4..(t + 1) * b * g4];
            let tanh_c = &trace.tanh_c[t * b * hd..(t + 1) * b * hd];
            for k in 0..b {
                let gk = &gates[k * g4..(k + 1) * g4];
                let (ig, fg, gg, og) = (&gk[..hd], &gk[hd..2 * hd], &gk[2 * hd..3 * hd], &gk[3 * hd..]);
                let tk = &tanh_c[k * hd..(k + 1) * hd];
                let cp = &c_prev[k * hd..(k + 1) * hd];
                let dhk = &work.dh[k * hd..(k + 1) * hd];
                let dck = &mut work.dc[k * hd..(k + 1) * hd];
                let dp = &mut work.dpre[k * g4..(k + 1) * g4];
                for j in 0..hd {
                    let d_o = dhk[j] * tk[j];
                    let dc = dhk[j] * og[j] * (1.0 - tk[j] * tk[j]) + dck[j];
                    dp[j] = dc * gg[j] * ig[j] * (1.0 - ig[j]);
                    dp[hd + j] = dc * cp[j] * fg[j] * (1.0 - fg[j]);
                    dp[2 * hd + j] = dc * ig[j] * (1.0 - gg[j] * gg[j]);
                    dp[3 * hd + j] = d_o * og[j] * (1.0 - og[j]);
                    dck[j] = dc * fg[j];
                }
                let row = trace.rows[t * b + k] as usize;
                let dt = &mut work.dtable[row * g4..(row + 1) * g4];
                for (x, y) in dt.iter_mut().zip(dp.iter()) {
                    *x += y;
                }
            }
            // dW_hh += dpreᵀ · h_prev ; dh = dpre · W_hh
            unsafe {
                matrixmultiply::sgemm(
                    g4,
                    b,
                    hd,
                    1.0,
                    work.dpre.as_ptr(),
                    1,
                    g4 as isize,
                    h_prev.as_ptr(),
                    hd as isize,
                    1,
                    1.0,
                    grad[o.w_hh..o.b_ih].as_mut_ptr(),
                    hd as isize,
                    1,
                );
                matrixmultiply::sgemm(
                    b,
                    g4,
                    hd,
                    1.0,
                    work.dpre.as_ptr(),
                    g4 as isize,
                    1,
                    self.w_hh().as_ptr(),
                    hd as isize,
                    1,
                    0.0,
                    work.dh.as_mut_ptr(),
                    hd as isize,
                    1,
                );
            }
        }
        // Per distinct token: the biases, W_ih and the embedding row.
        let e = self.shape.embedding;
        let w_ih = &self.params[o.w_ih..o.w_hh];
        for (u, &tok) in table.tokens.iter().enumerate() {
            let dt = &work.dtable[u * g4..(u + 1) * g4];
            for (x, y) in grad[o.b_ih..o.b_hh].iter_mut().zip(dt) {
                *x += y;
            }
            for (x, y) in grad[o.b_hh..o.w_out].iter_mut().zip(dt) {
                *x += y;
            }
            let emb_row = tok as usize * e;
            let emb = &self.params[emb_row..emb_row + e];
            let (g_emb, g_rest) = grad.split_at_mut(o.w_ih);
            let g_wih = &mut g_rest[..o.w_hh - o.w_ih];
            let g_e = &mut g_emb[emb_row..emb_row + e];
            for (r, &d) in dt.iter().enumerate() {
                if d == 0.0 {
                    continue;
                }
                let wrow = &w_ih[r * e..(r + 1) * e];
                let grow = &mut g_wih[r * e..(r + 1) * e];
                for j in 0..e {
                    g_e[j] += d * wrow[j];
                    grow[j] += d * emb[j];
                }
            }
        }
    }
}

/// The per-episode buffers of one [`Lstm::step`].
struct Cells<'a> {
    table: &'a InputTable,
    rows: &'a [u32],
    c_prev: &'a [f32],
    c: &'a mut [f32],
    h: &'a mut [f32],
    gates: &'a mut [f32],
    tanh_c: &'a mut [f32],
    probs: &'a mut [f32],
}

/// The projected input `W_ih · emb[token] + b_ih + b_hh` of each distinct
/// token met so far. Valid for one parameter vector: [`clear`](Self::clear)
/// it whenever the parameters change.
#[derive(Clone, Debug, Default)]
pub struct InputTable {
    slot: Vec<u32>,
    tokens: Vec<u32>,
    rows: Vec<f32>,
}

impl InputTable {
    /// Forgets every row.
    pub fn clear(&mut self) {
        for &t in &self.tokens {
            self.slot[t as usize] = u32::MAX;
        }
        self.tokens.clear();
        self.rows.clear();
    }

    /// Number of distinct tokens held.
    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    /// Whether no token is held.
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// The rows of `tokens`, projecting those not yet held.
    pub fn rows_for(&mut self, lstm: &Lstm, tokens: &[u32], rows: &mut [u32]) {
        for (r, &t) in rows.iter_mut().zip(tokens) {
            *r = self.row(lstm, t) as u32;
        }
    }

    /// A table holding every token of `lstm`'s vocabulary.
    pub fn complete(lstm: &Lstm) -> InputTable {
        let mut t = InputTable::default();
        for tok in 0..lstm.shape.vocabulary() as u32 {
            t.row(lstm, tok);
        }
        t
    }

    /// The row of `token`, if held.
    pub fn lookup(&self, token: u32) -> Option<u32> {
        self.slot.get(token as usize).copied().filter(|&s| s != u32::MAX)
    }

    fn row(&mut self, lstm: &Lstm, token: u32) -> usize {
        let vocab = lstm.shape.vocabulary();
        if self.slot.len() != vocab {
            self.slot = vec![u32::MAX; vocab];
            self.tokens.clear();
            self.rows.clear();
        }
        let s = self.slot[token as usize];
        if s != u32::MAX {
            return s as usize;
        }
        let (e, g4) = (lstm.shape.embedding, 4 * lstm.shape.hidden);
        let o = lstm.offsets;
        let emb = &lstm.params[token as usize * e..(token as usize + 1) * e];
        let w = &lstm.params[o.w_ih..o.w_hh];
        let (b1, b2) = (&lstm.params[o.b_ih..o.b_hh], &lstm.params[o.b_hh..o.w_out]);
        for r in 0..g4 {
            self.rows.push(fastmath::dot(&w[r * e..(r + 1) * e], emb) + b1[r] + b2[r]);
        }
        let row = self.tokens.len();
        self.slot[token as usize] = row as u32;
        self.tokens.push(token);
        row
    }
}

/// Everything a forward pass over `steps` steps of a batch records for the
/// backward pass.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// Episodes in the batch.
    pub batch: usize,
    /// Steps recorded.
    pub steps: usize,
    hidden: usize,
    /// `h_{t−1}` for `t = 0..=steps` (`h_{−1} = 0`), each `batch × hidden`.
    h: Vec<f32>,
    c: Vec<f32>,
    gates: Vec<f32>,
    tanh_c: Vec<f32>,
    /// Per step and episode: `π(· | history)`.
    pub probs: Vec<f32>,
    rows: Vec<u32>,
}

impl Trace {
    /// Empties the trace for a new batch; the initial state is zero.
    pub fn start(&mut self, batch: usize, hidden: usize) {
        self.batch = batch;
        self.hidden = hidden;
        self.steps = 0;
        // Buffers keep their length between batches: every entry is written
        // before it is read, so only the initial state needs zeroing.
        let n = batch * hidden;
        for v in [&mut self.h, &mut self.c] {
            if v.len() < n {
                v.resize(n, 0.0);
            }
            v[..n].fill(0.0);
        }
        self.probs.clear();
    }

    /// The hidden state after step `t` (`batch × hidden`).
    pub fn hidden(&self, t: usize) -> &[f32] {
        self.h(t + 1)
    }

    /// The cell state after step `t` (`batch × hidden`).
    pub fn cell_state(&self, t: usize) -> &[f32] {
        self.c(t + 1)
    }

    fn h(&self, t: usize) -> &[f32] {
        let n = self.batch * self.hidden;
        &self.h[t * n..(t + 1) * n]
    }

    fn c(&self, t: usize) -> &[f32] {
        let n = self.batch * self.hidden;
        &self.c[t * n..(t + 1) * n]
    }

    /// Runs one step on `tokens` and records it; returns this step's action
    /// probabilities (`batch × 4`).
    pub fn step(&mut self, lstm: &Lstm, table: &mut InputTable, tokens: &[u32]) -> &[f32] {
        let (b, hd) = (self.batch, self.hidden);
        let n = b * hd;
        let t = self.steps;
        grow(&mut self.h, (t + 2) * n);
        grow(&mut self.c, (t + 2) * n);
        grow(&mut self.gates, (t + 1) * 4 * n);
        grow(&mut self.tanh_c, (t + 1) * n);
        self.probs.resize((t + 1) * b * ACTIONS, 0.0);
        grow(&mut self.rows, (t + 1) * b);
        table.rows_for(lstm, tokens, &mut self.rows[t * b..(t + 1) * b]);
        let (h_prev, h) = self.h.split_at_mut((t + 1) * n);
        let (c_prev, c) = self.c.split_at_mut((t + 1) * n);
        lstm.step(
            table,
            &self.rows[t * b..(t + 1) * b],
            &h_prev[t * n..],
            &c_prev[t * n..],
            &mut h[..n],
            &mut c[..n],
            &mut self.gates[t * 4 * n..],
            &mut self.tanh_c[t * n..],
            &mut self.probs[t * b * ACTIONS..],
        );
        self.steps += 1;
        &self.probs[t * b * ACTIONS..]
    }
}

fn grow<T: Copy + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::default());
    }
}

/// Scratch space for [`Lstm::backward`].
#[derive(Clone, Debug, Default)]
pub struct BackwardWork {
    dh: Vec<f32>,
    dc: Vec<f32>,
    dpre: Vec<f32>,
    dtable: Vec<f32>,
}

/// Adam (Kingma & Ba) with PyTorch's defaults: β = (0.9, 0.999), ε = 1e-8.
#[derive(Clone, Debug)]
pub struct Adam {
    learning_rate: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    steps: i32,
}

impl Adam {
    /// An optimiser for `n` parameters.
    pub fn new(n: usize, learning_rate: f32) -> Adam {
        Adam { learning_rate, m: vec![0.0; n], v: vec![0.0; n], steps: 0 }
    }

    /// One descent step: `params ← params − lr · m̂ / (√v̂ + ε)`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        self.steps += 1;
        let c1 = 1.0 - B1.powi(self.steps);
        let c2 = 1.0 - B2.powi(self.steps);
        let lr = self.learning_rate;
        for ((p, g), (m, v)) in params.iter_mut().zip(grad).zip(self.m.iter_mut().zip(self.v.iter_mut())) {
            *m = B1 * *m + (1.0 - B1) * g;
            *v = B2 * *v + (1.0 - B2) * g * g;
            *p -= lr * (*m / c1) / ((*v / c2).sqrt() + 1e-8);
        }
    }
}

/// A trained LSTM ready to act: every token's input row precomputed, so it
/// can serve any number of episodes at once through [`SensingPolicy`](crate::policy::SensingPolicy).
/// Per-episode memory: `h`, `c` and the current action probabilities.
#[derive(Clone, Debug)]
pub struct FrozenLstm {
    lstm: Lstm,
    table: InputTable,
}

impl FrozenLstm {
    /// Precomputes the input table (`vocabulary × 4·hidden` floats).
    pub fn new(lstm: Lstm) -> FrozenLstm {
        let table = InputTable::complete(&lstm);
        FrozenLstm { lstm, table }
    }

    /// The network.
    pub fn lstm(&self) -> &Lstm {
        &self.lstm
    }

    /// Its complete input table.
    pub fn table(&self) -> &InputTable {
        &self.table
    }

    fn advance(&self, memory: &mut [f32], token: u32) {
        let hd = self.lstm.shape.hidden;
        let row = [self.table.lookup(token).expect("a complete table holds every token")];
        let (state, probs) = memory.split_at_mut(2 * hd);
        let prev = state.to_vec();
        let (h, c) = state.split_at_mut(hd);
        let mut gates = vec![0.0; 4 * hd];
        let mut tanh_c = vec![0.0; hd];
        self.lstm.step(&self.table, &row, &prev[..hd], &prev[hd..], h, c, &mut gates, &mut tanh_c, probs);
    }
}

impl crate::policy::SensingPolicy for FrozenLstm {
    fn describe(&self) -> String {
        format!("lstm(hidden {})", self.lstm.shape.hidden)
    }
    fn memory_len(&self) -> usize {
        2 * self.lstm.shape.hidden + ACTIONS
    }
    fn reset(&self, memory: &mut [f32]) {
        memory.fill(0.0);
        self.advance(memory, START_TOKEN);
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ACTIONS] {
        let p = &memory[2 * self.lstm.shape.hidden..];
        [p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64]
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.advance(memory, token(action, observation, self.lstm.shape.observations));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The AVX2 build of the pointwise kernel rounds exactly like the portable one.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_and_portable_kernels_agree_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let shape = LstmShape { observations: 9, embedding: 16, hidden: 24 };
        let lstm = Lstm::init(shape, &mut rng);
        let table = InputTable::complete(&lstm);
        let b = 13;
        let rows: Vec<u32> = (0..b).map(|k| (k * 5 % shape.vocabulary()) as u32).collect();
        let c_prev: Vec<f32> = (0..b * 24).map(|_| rng.random_range(-3.0..3.0)).collect();
        let gates0: Vec<f32> = (0..b * 96).map(|_| rng.random_range(-6.0..6.0)).collect();
        let run = |avx: bool| {
            let (mut c, mut h, mut gates, mut tanh_c, mut probs) = (vec![0.0; b * 24], vec![0.0; b * 24], gates0.clone(), vec![0.0; b * 24], vec![0.0; b * 4]);
            let cells = Cells { table: &table, rows: &rows, c_prev: &c_prev, c: &mut c, h: &mut h, gates: &mut gates, tanh_c: &mut tanh_c, probs: &mut probs };
            if avx {
                unsafe { lstm.cells_avx2(cells) }
            } else {
                lstm.cells(cells)
            }
            (c, h, gates, tanh_c, probs)
        };
        assert_eq!(run(true), run(false));
    }
}
