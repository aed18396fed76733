//! The LSTM's three recurrent products, `h · W_hhᵀ`, `dpre · W_hh` and `dpreᵀ · h`, without packing.
//!
//! A general `sgemm` copies both operands into packed panels on every call. Here every product has a
//! right-hand operand that is already row-major and contiguous (`W_hhᵀ`, kept transposed once per
//! parameter vector; `W_hh` itself; the trace's `h`), and the left-hand one is read a number at a time,
//! so neither needs copying: at the paper's size and at 40×40 packing was 6–10 % of a training
//! iteration.
//!
//! A key design decision made here is that every element is summed exactly as `matrixmultiply` sums
//! it on a machine with FMA: one fused multiply-add per term in index order from zero, in blocks of
//! 256 terms each added to the output, so the results are the same bits as before (a test holds the
//! two equal). Where AVX-512 is missing, or a width is not a multiple of 16, the product is
//! `matrixmultiply`'s.

/// `matrixmultiply`'s block of terms (its `S_KC`): a sum over more terms is cut into blocks of this many,
/// each block's sum added to the output in turn.
const TERMS_PER_BLOCK: usize = 256;

/// `C ← A·B` (`accumulate` false) or `C ← C + A·B`, with `A` an `m × k` matrix read at
/// `a[r·rsa + j·csa]`, `B` a row-major `k × n` matrix and `C` a row-major `m × n` one.
///
/// # Panics
/// If a slice is too short for its matrix.
#[allow(clippy::too_many_arguments)]
pub(super) fn multiply(m: usize, k: usize, n: usize, a: &[f32], rsa: usize, csa: usize, b: &[f32], c: &mut [f32], accumulate: bool) {
    if m == 0 || n == 0 {
        return;
    }
    assert!((k == 0 || a.len() > (m - 1) * rsa + (k - 1) * csa) && b.len() >= k * n && c.len() >= m * n, "operands too short");
    #[cfg(target_arch = "x86_64")]
    if n.is_multiple_of(16) && k > 0 && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is present (checked just above) and the slices hold the matrices (asserted).
        unsafe { avx512::multiply(m, k, n, a.as_ptr(), rsa, csa, b.as_ptr(), c.as_mut_ptr(), accumulate) };
        return;
    }
    // SAFETY: the slices hold the matrices (asserted above).
    unsafe {
        matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), rsa as isize, csa as isize, b.as_ptr(), n as isize, 1, if accumulate { 1.0 } else { 0.0 }, c.as_mut_ptr(), n as isize, 1);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::TERMS_PER_BLOCK;

    /// [`super::multiply`] in tiles of up to 4 rows × 64 columns, each element in its own register.
    ///
    /// # Safety
    /// AVX-512F must be present, `n` a multiple of 16, `k > 0`, and the pointers must hold the matrices.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn multiply(m: usize, k: usize, n: usize, a: *const f32, rsa: usize, csa: usize, b: *const f32, c: *mut f32, accumulate: bool) {
        let mut first = 0;
        while first < k {
            let terms = TERMS_PER_BLOCK.min(k - first);
            let add = accumulate || first > 0;
            let (a, b) = (a.add(first * csa), b.add(first * n));
            let mut r = 0;
            while r < m {
                let rows = 4.min(m - r);
                let mut col = 0;
                while col < n {
                    let at = (a.add(r * rsa), b.add(col), c.add(r * n + col));
                    match (rows, ((n - col) / 16).min(4)) {
                        (4, 4) => tile::<4, 4>(terms, n, rsa, csa, at, add),
                        (4, 3) => tile::<4, 3>(terms, n, rsa, csa, at, add),
                        (4, 2) => tile::<4, 2>(terms, n, rsa, csa, at, add),
                        (4, _) => tile::<4, 1>(terms, n, rsa, csa, at, add),
                        (_, 4) => rows_one_by_one::<4>(rows, terms, n, rsa, csa, at, add),
                        (_, 3) => rows_one_by_one::<3>(rows, terms, n, rsa, csa, at, add),
                        (_, 2) => rows_one_by_one::<2>(rows, terms, n, rsa, csa, at, add),
                        _ => rows_one_by_one::<1>(rows, terms, n, rsa, csa, at, add),
                    }
                    col += 64;
                }
                r += 4;
            }
            first += terms;
        }
    }

    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rows_one_by_one<const V: usize>(rows: usize, terms: usize, n: usize, rsa: usize, csa: usize, (a, b, c): (*const f32, *const f32, *mut f32), add: bool) {
        for i in 0..rows {
            tile::<1, V>(terms, n, rsa, csa, (a.add(i * rsa), b, c.add(i * n)), add);
        }
    }

    /// An `R × 16·V` tile of `C`: `terms` terms per element, one FMA each, in order, from zero.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn tile<const R: usize, const V: usize>(terms: usize, n: usize, rsa: usize, csa: usize, (a, b, c): (*const f32, *const f32, *mut f32), add: bool) {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        for j in 0..terms {
            let row = b.add(j * n);
            let mut bv = [_mm512_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm512_loadu_ps(row.add(16 * v));
            }
            for (i, acc) in acc.iter_mut().enumerate() {
                let x = _mm512_set1_ps(*a.add(i * rsa + j * csa));
                for v in 0..V {
                    acc[v] = _mm512_fmadd_ps(x, bv[v], acc[v]);
                }
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            for (v, &s) in acc.iter().enumerate() {
                let out = c.add(i * n + 16 * v);
                let s = if add { _mm512_add_ps(_mm512_loadu_ps(out), s) } else { s };
                _mm512_storeu_ps(out, s);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The same bits as `matrixmultiply` for every shape the LSTM uses and the edges around them:
    /// rows not a multiple of 4, widths of 1–5 vectors, more terms than one block, strided `A`.
    #[test]
    fn equals_matrixmultiply_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for &(m, k, n) in &[(100, 64, 256), (100, 256, 64), (256, 100, 64), (1, 8, 32), (7, 300, 80), (5, 600, 16), (13, 3, 48), (3, 1, 16), (9, 17, 24), (4, 0, 16)] {
            for transposed in [false, true] {
                let (rsa, csa) = if transposed { (1, m) } else { (k, 1) };
                let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-2.0..2.0)).collect();
                let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-2.0..2.0)).collect();
                let start: Vec<f32> = (0..m * n).map(|_| rng.random_range(-2.0..2.0)).collect();
                for accumulate in [false, true] {
                    let mut ours = start.clone();
                    multiply(m, k, n, &a, rsa, csa, &b, &mut ours, accumulate);
                    let mut theirs = start.clone();
                    unsafe {
                        matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), rsa as isize, csa as isize, b.as_ptr(), n as isize, 1, if accumulate { 1.0 } else { 0.0 }, theirs.as_mut_ptr(), n as isize, 1);
                    }
                    let differ = ours.iter().zip(&theirs).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
                    assert_eq!(differ, 0, "{m}×{k}×{n}, transposed {transposed}, accumulate {accumulate}");
                    // And the product itself, against a plain sum in f64.
                    for (e, &x) in ours.iter().enumerate() {
                        let (r, col) = (e / n, e % n);
                        let exact: f64 = (0..k).map(|j| a[r * rsa + j * csa] as f64 * b[j * n + col] as f64).sum::<f64>() + if accumulate { start[e] as f64 } else { 0.0 };
                        assert!((x as f64 - exact).abs() < 1e-4 * (1.0 + exact.abs()) * k.max(1) as f64, "{m}×{k}×{n}: {x} against {exact}");
                    }
                }
            }
        }
    }
}
