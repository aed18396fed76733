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
//! two equal). The products are made with AVX-512 where the CPU has it and the output's width is a
//! multiple of 16, else with AVX2 and FMA where it has those, the width is a multiple of 8 and `B`
//! fits a first-level cache ([`AVX2_TILED_MAX_RIGHT_BYTES`]), else by `matrixmultiply`.

/// `matrixmultiply`'s block of terms (its `S_KC`): a sum over more terms is cut into blocks of this many,
/// each block's sum added to the output in turn.
const TERMS_PER_BLOCK: usize = 256;

/// The largest right-hand operand the AVX2 tiles take: each 4-row tile reads all of `B` again, which is
/// cheap while `B` stays in a core's first-level cache (32 KiB on the machines measured), and
/// `matrixmultiply`'s packing pays for itself beyond. At width 32 (the site width) every product's `B`
/// fits, and a 40×40 site iteration took about 0.9 of the time it took with `matrixmultiply`; at the
/// paper's width 64 tiles for every product were no faster (BENCHMARKS.md).
const AVX2_TILED_MAX_RIGHT_BYTES: usize = 32 * 1024;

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
    if n.is_multiple_of(avx512::LANES) && k > 0 && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is present (checked just above) and the slices hold the matrices (asserted).
        unsafe { avx512::multiply(m, k, n, a.as_ptr(), rsa, csa, b.as_ptr(), c.as_mut_ptr(), accumulate) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if n.is_multiple_of(avx2::LANES) && k > 0 && k * n * 4 <= AVX2_TILED_MAX_RIGHT_BYTES && std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: AVX2 and FMA are present (checked just above) and the slices hold the matrices (asserted).
        unsafe { avx2::multiply(m, k, n, a.as_ptr(), rsa, csa, b.as_ptr(), c.as_mut_ptr(), accumulate) };
        return;
    }
    // SAFETY: the slices hold the matrices (asserted above).
    unsafe {
        matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), rsa as isize, csa as isize, b.as_ptr(), n as isize, 1, if accumulate { 1.0 } else { 0.0 }, c.as_mut_ptr(), n as isize, 1);
    }
}

/// One module per vector width: [`super::multiply`] in tiles of up to 4 rows × `max_vectors` vectors
/// of columns (as many accumulators as the width's registers hold), each element of the tile in its own register, one FMA per term in index order from zero.
macro_rules! tiled_multiply {
    ($name:ident, $feature:literal, $vector:ty, $lanes:literal, $max_vectors:literal, $zero:ident, $load:ident, $store:ident, $broadcast:ident, $fma:ident, $add:ident) => {
        #[cfg(target_arch = "x86_64")]
        mod $name {
            use std::arch::x86_64::*;

            use super::TERMS_PER_BLOCK;

            /// Columns of one vector.
            pub(super) const LANES: usize = $lanes;

            /// [`super::multiply`], tile by tile.
            ///
            /// # Safety
            /// The target feature must be present, `n` a multiple of [`LANES`], `k > 0`, and the pointers
            /// must hold the matrices.
            #[target_feature(enable = $feature)]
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
                            let vectors = ((n - col) / LANES).min($max_vectors);
                            match (rows, vectors) {
                                (4, 4) => tile::<4, 4>(terms, n, rsa, csa, at, add),
                                (4, 3) => tile::<4, 3>(terms, n, rsa, csa, at, add),
                                (4, 2) => tile::<4, 2>(terms, n, rsa, csa, at, add),
                                (4, _) => tile::<4, 1>(terms, n, rsa, csa, at, add),
                                (_, 4) => rows_one_by_one::<4>(rows, terms, n, rsa, csa, at, add),
                                (_, 3) => rows_one_by_one::<3>(rows, terms, n, rsa, csa, at, add),
                                (_, 2) => rows_one_by_one::<2>(rows, terms, n, rsa, csa, at, add),
                                _ => rows_one_by_one::<1>(rows, terms, n, rsa, csa, at, add),
                            }
                            col += vectors * LANES;
                        }
                        r += 4;
                    }
                    first += terms;
                }
            }

            #[target_feature(enable = $feature)]
            #[allow(clippy::too_many_arguments)]
            unsafe fn rows_one_by_one<const V: usize>(rows: usize, terms: usize, n: usize, rsa: usize, csa: usize, (a, b, c): (*const f32, *const f32, *mut f32), add: bool) {
                for i in 0..rows {
                    tile::<1, V>(terms, n, rsa, csa, (a.add(i * rsa), b, c.add(i * n)), add);
                }
            }

            /// An `R × LANES·V` tile of `C`: `terms` terms per element, one FMA each, in order, from zero.
            #[target_feature(enable = $feature)]
            #[inline]
            unsafe fn tile<const R: usize, const V: usize>(terms: usize, n: usize, rsa: usize, csa: usize, (a, b, c): (*const f32, *const f32, *mut f32), add: bool) {
                let mut acc: [[$vector; V]; R] = [[$zero(); V]; R];
                for j in 0..terms {
                    let row = b.add(j * n);
                    let mut bv: [$vector; V] = [$zero(); V];
                    for (v, x) in bv.iter_mut().enumerate() {
                        *x = $load(row.add(LANES * v));
                    }
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let x = $broadcast(*a.add(i * rsa + j * csa));
                        for v in 0..V {
                            acc[v] = $fma(x, bv[v], acc[v]);
                        }
                    }
                }
                for (i, acc) in acc.iter().enumerate() {
                    for (v, &s) in acc.iter().enumerate() {
                        let out = c.add(i * n + LANES * v);
                        let s = if add { $add($load(out), s) } else { s };
                        $store(out, s);
                    }
                }
            }
        }
    };
}

// 32 vector registers: tiles of up to 4 × 4 vectors (16 accumulators).
tiled_multiply!(avx512, "avx512f", __m512, 16, 4, _mm512_setzero_ps, _mm512_loadu_ps, _mm512_storeu_ps, _mm512_set1_ps, _mm512_fmadd_ps, _mm512_add_ps);
// 16 vector registers: tiles of up to 4 × 2 vectors (8 accumulators, 2 of `B`, 1 of `A`).
tiled_multiply!(avx2, "avx2,fma", __m256, 8, 2, _mm256_setzero_ps, _mm256_loadu_ps, _mm256_storeu_ps, _mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The same bits as `matrixmultiply` for every shape the LSTM uses and the edges around them:
    /// rows not a multiple of 4, widths of 1–5 vectors, more terms than one block, strided `A`; at
    /// widths 64 and 32 and on either side of the AVX2 tiles' size limit.
    #[test]
    fn equals_matrixmultiply_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for &(m, k, n) in &[(100, 64, 256), (100, 256, 64), (256, 100, 64), (1, 8, 32), (7, 300, 80), (5, 600, 16), (13, 3, 48), (3, 1, 16), (9, 17, 24), (4, 0, 16), (100, 32, 128), (100, 128, 32), (128, 100, 32), (6, 300, 24), (3, 520, 8)] {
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
