//! Back-propagation through time over a recorded [`Trace`].

use super::{InputTable, Lstm, Trace, ACTIONS};

impl Lstm {

    /// Gradient of `J = Σ_b Σ_t dlogits-weighted log-probabilities` given the
    /// recorded forward pass: accumulates into `grad` (same layout as the
    /// parameters). `dlogits` holds, per step and episode, `∂J/∂logits`.
    pub fn backward(&self, trace: &Trace, table: &InputTable, dlogits: &[f32], grad: &mut [f32], work: &mut BackwardWork) {
        // The pointwise loops are most of what is not a matrix product; compile them again for AVX2
        // and pick at run time, as the forward pass's cells. Without FMA contraction both versions
        // round identically.
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { self.backward_avx2(trace, table, dlogits, grad, work) };
            return;
        }
        self.backward_portable(trace, table, dlogits, grad, work);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn backward_avx2(&self, trace: &Trace, table: &InputTable, dlogits: &[f32], grad: &mut [f32], work: &mut BackwardWork) {
        self.backward_portable(trace, table, dlogits, grad, work);
    }

    #[inline(always)]
    fn backward_portable(&self, trace: &Trace, table: &InputTable, dlogits: &[f32], grad: &mut [f32], work: &mut BackwardWork) {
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
            super::gemm::multiply(g4, b, hd, &work.dpre, 1, g4, h_prev, &mut grad[o.w_hh..o.b_ih], true);
            super::gemm::multiply(b, g4, hd, &work.dpre, g4, 1, self.w_hh(), &mut work.dh, false);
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

/// Scratch space for [`Lstm::backward`].
#[derive(Clone, Debug, Default)]
pub struct BackwardWork {
    dh: Vec<f32>,
    dc: Vec<f32>,
    dpre: Vec<f32>,
    dtable: Vec<f32>,
}
