//! The batched forward pass: one time step for a batch of episodes, the
//! table of projected input rows, and the trace back-propagation needs.

use super::{grow, Lstm, ACTIONS};
use crate::fastmath;

impl Lstm {

    pub(super) fn w_hh(&self) -> &[f32] {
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
        super::gemm::multiply(b, hd, g4, h_prev, hd, 1, self.w_hh_transposed(), gates, false);
        let cells = Cells { table, rows, c_prev, c, h, gates, tanh_c, probs };
        // The pointwise work dominates once the GEMM is done; compile it again
        // for AVX-512 and for AVX2 and pick at run time. Without FMA
        // contraction every version rounds identically.
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { self.cells_avx512(cells) };
            return;
        }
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

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn cells_avx512(&self, cells: Cells<'_>) {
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
    pub(super) tokens: Vec<u32>,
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
    pub(super) gates: Vec<f32>,
    pub(super) tanh_c: Vec<f32>,
    /// Per step and episode: `π(· | history)`.
    pub probs: Vec<f32>,
    pub(super) rows: Vec<u32>,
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

    pub(super) fn h(&self, t: usize) -> &[f32] {
        let n = self.batch * self.hidden;
        &self.h[t * n..(t + 1) * n]
    }

    pub(super) fn c(&self, t: usize) -> &[f32] {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::lstm::{LstmShape, TokenMap};
    use rand::{Rng, SeedableRng};

    /// The AVX2 and AVX-512 builds of the pointwise kernel round exactly like the portable one.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn simd_and_portable_kernels_agree_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let shape = LstmShape { tokens: TokenMap::with_radius(1), embedding: 16, hidden: 24 };
        let lstm = Lstm::init(shape, &mut rng);
        let table = InputTable::complete(&lstm);
        let b = 13;
        let rows: Vec<u32> = (0..b).map(|k| (k * 5 % shape.vocabulary()) as u32).collect();
        let c_prev: Vec<f32> = (0..b * 24).map(|_| rng.random_range(-3.0..3.0)).collect();
        let gates0: Vec<f32> = (0..b * 96).map(|_| rng.random_range(-6.0..6.0)).collect();
        let run = |kernel: &str| {
            let (mut c, mut h, mut gates, mut tanh_c, mut probs) = (vec![0.0; b * 24], vec![0.0; b * 24], gates0.clone(), vec![0.0; b * 24], vec![0.0; b * ACTIONS]);
            let cells = Cells { table: &table, rows: &rows, c_prev: &c_prev, c: &mut c, h: &mut h, gates: &mut gates, tanh_c: &mut tanh_c, probs: &mut probs };
            match kernel {
                // SAFETY: each is called only where its features were detected.
                "avx2" => unsafe { lstm.cells_avx2(cells) },
                "avx512" => unsafe { lstm.cells_avx512(cells) },
                _ => lstm.cells(cells),
            }
            (c, h, gates, tanh_c, probs)
        };
        let portable = run("portable");
        let mut checked = 0;
        for (kernel, present) in [("avx2", std::is_x86_feature_detected!("avx2")), ("avx512", std::is_x86_feature_detected!("avx512f"))] {
            if present {
                assert!(run(kernel) == portable, "{kernel}");
                checked += 1;
            }
        }
        eprintln!("{checked} SIMD builds checked against the portable one");
    }
}
