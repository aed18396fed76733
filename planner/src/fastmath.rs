//! Branch-free `exp`, `sigmoid` and `tanh` for `f32` slices, and sums of
//! `x log2 x` for `f64` slices.
//!
//! The LSTM spends a large share of its time in transcendental functions;
//! std's scalar `expf` does not vectorise. These versions are written so that
//! LLVM vectorises them over a slice, and are accurate to a few ulp (checked
//! against `f64` in the tests), which keeps the analytic gradients consistent
//! with the forward pass.
//!
//! The information-gain policies ([`crate::policy::myopic`]) spend theirs in `log2`, thousands of calls per
//! decision. [`x_log2_x`] is made of the basic operations only (no fused multiply-add, which Rust
//! never contracts to), so its vectorised builds round exactly as the scalar one: a policy's choices do
//! not depend on the machine.

/// `e^x`, relative error below 3e-7 for |x| ≤ 87; saturates outside.
#[inline(always)]
// Not `clamp`: this maps NaN to −87 (a finite result) where `clamp` would keep it.
#[allow(clippy::manual_clamp)]
pub fn exp(x: f32) -> f32 {
    let x = x.max(-87.0).min(87.0);
    // x = n ln2 + r, |r| ≤ ln2 / 2; round-to-nearest by the 1.5·2^23 trick,
    // which also leaves n in the low mantissa bits: no float-to-int conversion,
    // so the loop vectorises.
    const MAGIC: f32 = 12_582_912.0;
    let shifted = x * std::f32::consts::LOG2_E + MAGIC;
    let n = shifted - MAGIC;
    let n_int = shifted.to_bits().wrapping_sub(MAGIC.to_bits()) as i32;
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    // Minimax-style polynomial for e^r on [-ln2/2, ln2/2] (Taylor to degree 6).
    let p = 1.0
        + r * (1.0 + r * (0.5 + r * (0.166_666_67 + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    let scale = f32::from_bits(((n_int + 127) as u32) << 23);
    p * scale
}

/// `1 / (1 + e^-x)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x`, as `1 − 2 / (e^{2x} + 1)`.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// `Σ a_i b_i` with eight independent partial sums (vectorisable; the
/// summation order is fixed, so results are deterministic).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let mut ca = a.chunks_exact(8);
    let mut cb = b.chunks_exact(8);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// `Σ values` in `f64` with eight running sums (`values[i]` in sum `i % 8`) combined pairwise: the
/// same bits on every target, and no chain of dependent additions through a long slice (a site's belief
/// has tens of thousands of states).
pub fn sum<T: Copy + Into<f64>>(values: &[T]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = values.chunks_exact(8);
    for chunk in &mut chunks {
        for (a, &x) in acc.iter_mut().zip(chunk) {
            *a += x.into();
        }
    }
    for (a, &x) in acc.iter_mut().zip(chunks.remainder()) {
        *a += x.into();
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// `x log2 x` for a normal positive `x`, 0 for every other `x` (zero, subnormal — where
/// `|x log2 x| < 2e-305` — negative or NaN); within a few ulp of `x * x.log2()`.
#[inline(always)]
pub fn x_log2_x(x: f64) -> f64 {
    const MANTISSA: u64 = (1 << 52) - 1;
    // 2^52 as bits: OR-ing a small integer into its mantissa and subtracting 2^52 converts it exactly,
    // without an integer-to-float conversion (which AVX2 lacks for 64-bit lanes).
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    // 1/(2j + 1) for j = 1..=9: ln m = 2 atanh s = 2 s (1 + s²/3 + s⁴/5 + …), and with
    // |s| ≤ (√2 − 1)/(√2 + 1) < 0.1716 the first omitted term, s^20/21, is below 1e-17 of the sum.
    const ODD: [f64; 9] = [1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0, 1.0 / 11.0, 1.0 / 13.0, 1.0 / 15.0, 1.0 / 17.0, 1.0 / 19.0];
    let bits = x.to_bits();
    let biased = (bits >> 52) & 0x7ff;
    // x = 2^e · m with m in [1, 2), then in [√½, √2) (halved, e raised) so that ln m has no cancellation.
    let m = f64::from_bits((bits & MANTISSA) | 1.0f64.to_bits());
    let high = m > std::f64::consts::SQRT_2;
    let m = if high { m * 0.5 } else { m };
    let e = (f64::from_bits(TWO_52.to_bits() | (biased + high as u64)) - TWO_52) - 1023.0;
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut series = ODD[8];
    for c in ODD[..8].iter().rev() {
        series = series * s2 + c;
    }
    let ln_m = 2.0 * s + 2.0 * s * (s2 * series);
    let value = x * (e + ln_m * std::f64::consts::LOG2_E);
    if x >= f64::MIN_POSITIVE {
        value
    } else {
        0.0
    }
}

/// Each of `values` replaced by its [`x_log2_x`], vectorised: the same bits on every target (module doc).
pub fn x_log2_x_in_place(values: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { x_log2_x_avx512(values) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { x_log2_x_avx2(values) };
        }
    }
    x_log2_x_portable(values)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn x_log2_x_avx512(values: &mut [f64]) {
    x_log2_x_portable(values)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn x_log2_x_avx2(values: &mut [f64]) {
    x_log2_x_portable(values)
}

#[inline(always)]
fn x_log2_x_portable(values: &mut [f64]) {
    for v in values {
        *v = x_log2_x(*v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accurate_against_f64() {
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for i in -20_000..=20_000 {
            let x = i as f32 * 0.004;
            let e = (x as f64).exp();
            let rel = ((exp(x) as f64 - e) / e).abs();
            worst.0 = worst.0.max(rel);
            worst.1 = worst.1.max((sigmoid(x) as f64 - 1.0 / (1.0 + (-(x as f64)).exp())).abs());
            worst.2 = worst.2.max((tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(worst.0 < 3e-7, "exp relative error {}", worst.0);
        assert!(worst.1 < 2e-7, "sigmoid absolute error {}", worst.1);
        assert!(worst.2 < 4e-7, "tanh absolute error {}", worst.2);
        assert!(sigmoid(-200.0) > 0.0 && sigmoid(-200.0) < 1e-37 && sigmoid(200.0) == 1.0);
        assert!(tanh(100.0) == 1.0 && tanh(-100.0) == -1.0);
        let a: Vec<f32> = (0..21).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..21).map(|i| 1.0 - i as f32 * 0.25).collect();
        let exact: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
        assert!((dot(&a, &b) as f64 - exact).abs() < 1e-4);
    }

    #[test]
    fn x_log2_x_is_within_a_few_ulp_of_std() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut worst = 0.0f64;
        let specials = [1.0, 0.5, 2.0, std::f64::consts::SQRT_2, std::f64::consts::FRAC_1_SQRT_2, 1.0 - 1e-16, 1.0 + 2e-16, 0.999, 1e-300, f64::MIN_POSITIVE, 3.0, 1e300];
        let mut xs: Vec<f64> = specials.to_vec();
        xs.extend((0..200_000).map(|_| 10f64.powf(rng.random_range(-300.0..3.0))));
        xs.extend((0..100_000).map(|_| rng.random_range(0.5..2.0)));
        for x in xs {
            let reference = x * x.log2();
            let ulp = (reference.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
            worst = worst.max((x_log2_x(x) - reference).abs() / ulp);
        }
        assert!(worst <= 4.0, "{worst} ulp");
        for x in [0.0, -0.0, -1.0, 1e-310, f64::NAN, -f64::INFINITY] {
            assert_eq!(x_log2_x(x).to_bits(), 0.0f64.to_bits(), "{x}");
        }
    }

    #[test]
    fn sum_adds_in_eight_running_sums() {
        // Integers add exactly in any order: the total must be right.
        let integers: Vec<f64> = (0..1003).map(|i| (i % 17) as f64).collect();
        assert_eq!(sum(&integers), integers.iter().sum::<f64>());
        // Its own order: 1 in sum 0, 2^-53 in sums 1 to 7, each lost against 1 alone (the plain sum
        // loses them all) but not against the others, combined (0 + 4) + (1 + 5), (2 + 6) + (3 + 7).
        let tiny = f64::EPSILON / 2.0;
        let mut values = vec![1.0];
        values.extend([tiny; 7]);
        assert_eq!(values.iter().sum::<f64>(), 1.0);
        assert_eq!(sum(&values), ((1.0 + tiny) + (tiny + tiny)) + ((tiny + tiny) + (tiny + tiny)));
        assert!(sum(&values) > 1.0);
        assert_eq!(sum::<f64>(&[]), 0.0);
    }

    #[test]
    fn the_vector_builds_round_as_the_scalar_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let values: Vec<f64> = (0..1000).map(|_| if rng.random::<f64>() < 0.2 { 0.0 } else { rng.random::<f64>().powi(3) }).collect();
        let mut vectorised = values.clone();
        x_log2_x_in_place(&mut vectorised);
        for (x, v) in values.iter().zip(&vectorised) {
            assert_eq!(v.to_bits(), std::hint::black_box(x_log2_x)(*x).to_bits(), "{x}");
        }
    }
}
