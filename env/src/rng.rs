//! Per-car random streams that vectorise: SplitMix64 counters and an exact Box–Muller transform
//! built on branch-free `ln`/`sin`/`cos` polynomials (the library versions are opaque calls that
//! keep the batched loop scalar).
//!
//! Each car owns one `u64` state; `seed + car_index` selects the stream, so a car's road does not
//! depend on how many cars run beside it or on the thread that steps it.

use crate::real::Real;

/// SplitMix64's increment (the golden ratio in 64-bit fixed point).
pub const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's output mix (Stafford variant 13): a bijection with full avalanche.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Initial state of the stream `seed + index` (hashed twice so that nearby seeds and nearby cars
/// start at unrelated points of the 2⁶⁴ cycle).
pub fn stream_state(seed: u64, index: u64) -> u64 {
    mix64(mix64(seed.wrapping_add(index)) ^ 0x5851_f42d_4c95_7f2d)
}

/// Advances a stream and returns a uniform in the open interval (0, 1) with 53 random bits.
#[inline(always)]
pub fn next_uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(GAMMA);
    let bits = mix64(*state) >> 11;
    (u53_to_f64(bits) + 0.5) * (1.0 / 9_007_199_254_740_992.0)
}

/// `bits as f64` for `bits < 2⁵³`, exactly (the same value as the cast), in integer and
/// floating-point operations that vectorise on AVX2. The cast itself needs AVX-512 to vectorise:
/// without it LLVM moves every lane to a general register for a scalar `cvtsi2sd` (~10 instructions
/// per 4 lanes; two of those `cvtsi2sd` were among the step's five hottest instructions in perf on
/// an AVX2 machine).
///
/// The high 21 bits become `2⁸⁴ + hi·2³²` and the low 32 bits `2⁵² + lo` by writing them into the
/// mantissas of those powers of two; `(2⁸⁴ + hi·2³²) − (2⁸⁴ + 2⁵²)` is a multiple of 2³² below 2⁵³
/// and adding `2⁵² + lo` gives an integer below 2⁵³: both operations are exact.
#[inline(always)]
pub fn u53_to_f64(bits: u64) -> f64 {
    debug_assert!(bits < 1 << 53);
    let hi = f64::from_bits(0x4530_0000_0000_0000 | (bits >> 32)); // 2^84 + hi 2^32
    let lo = f64::from_bits(0x4330_0000_0000_0000 | (bits & 0xffff_ffff)); // 2^52 + lo
    (hi - f64::from_bits(0x4530_0000_0010_0000)) + lo // 2^84 + 2^52
}

/// Moves a stream back by `pairs` calls of [`normal_pair`] (two uniforms each): SplitMix64 is a
/// counter, so this is exact.
#[inline]
pub fn rewind_pairs(state: &mut u64, pairs: u64) {
    *state = state.wrapping_sub(GAMMA.wrapping_mul(2 * pairs));
}

/// `c[0] + x (c[1] + x (c[2] + ...))` with fused multiply-adds.
#[inline(always)]
fn horner<R: Real, const K: usize>(x: R, c: &[R; K]) -> R {
    let mut p = c[K - 1];
    for i in (0..K - 1).rev() {
        p = p.mul_add(x, c[i]);
    }
    p
}

/// Natural logarithm for finite x > 0 (normal numbers), |relative error| < 2e-15, branch-free.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    const LN2: f64 = std::f64::consts::LN_2;
    let bits = x.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * m } else { m };
    let e = if big { e + 1 } else { e } as f64;
    // ln(m) = 2 atanh(s), s = (m − 1)/(m + 1), |s| ≤ 0.1716: the series to s¹⁷ leaves < 1e-16.
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let c = [1.0, 1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0, 1.0 / 11.0, 1.0 / 13.0, 1.0 / 15.0, 1.0 / 17.0];
    let p = horner(s2, &c);
    e.mul_add(LN2, 2.0 * s * p)
}

/// `(sin 2πt, cos 2πt)` for t in [0, 1], branch-free, |error| < 1e-15.
#[inline(always)]
pub fn sincos_turns(t: f64) -> (f64, f64) {
    // Quadrant k = round(4t); remainder r in [−1/8, 1/8] turns, x = 2πr in [−π/4, π/4].
    let k = (4.0 * t + 0.5).floor();
    let x = (t - 0.25 * k) * std::f64::consts::TAU;
    let x2 = x * x;
    // Taylor series to x¹⁷ / x¹⁶: the first omitted term is below 5e-18 at π/4.
    let sc = [
        1.0,
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
    ];
    let cc = [
        1.0,
        -0.5,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    let s = x * horner(x2, &sc);
    let c = horner(x2, &cc);
    let q = k - 4.0 * (0.25 * k).floor(); // k mod 4, as a float in {0, 1, 2, 3}
    let (sin, cos) = if q == 0.0 {
        (s, c)
    } else if q == 1.0 {
        (c, -s)
    } else if q == 2.0 {
        (-s, -c)
    } else {
        (-c, s)
    };
    (sin, cos)
}

/// Advances a stream and returns a uniform in the open interval (0, 1) with 23 random bits, the
/// draw of [`next_uniform`] to within 2⁻²⁴: `(k + ½)/2²³` for the top 23 bits `k`, which float32
/// holds exactly (24 bits and a half-step offset would need 25 and round the top draw to 1).
#[inline(always)]
pub fn next_uniform_f32(state: &mut u64) -> f32 {
    *state = state.wrapping_add(GAMMA);
    // 23 bits fit an i32, whose conversion to f32 vectorises (and is exact below 2^24)
    let bits = (mix64(*state) >> 41) as i32;
    (bits as f32 + 0.5) * (1.0 / 8_388_608.0)
}

/// [`ln`] in float32 for finite x > 0 (normal numbers), |relative error| < 3e-7, branch-free.
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const LN2: f32 = std::f32::consts::LN_2;
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    let m = if big { 0.5 * m } else { m };
    let e = if big { e + 1 } else { e } as f32;
    // ln(m) = 2 atanh(s), |s| ≤ 0.1716: the series to s⁹ leaves < 3e-9, below float32's ulp
    let s = (m - 1.0) / (m + 1.0);
    let p = horner(s * s, &[1.0, 1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0]);
    e.mul_add(LN2, 2.0 * s * p)
}

/// [`sincos_turns`] in float32, |error| < 3e-7.
#[inline(always)]
pub fn sincos_turns_f32(t: f32) -> (f32, f32) {
    // t − k/4 is exact (Sterbenz), so the reduction adds no error
    let k = (4.0 * t + 0.5).floor();
    let x = (t - 0.25 * k) * std::f32::consts::TAU;
    let x2 = x * x;
    // Taylor series to x⁹ / x¹⁰: the first omitted terms are below 2e-9 at π/4
    let s = x * horner(x2, &[1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362_880.0]);
    let c = horner(x2, &[1.0, -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40_320.0, -1.0 / 3_628_800.0]);
    let q = k - 4.0 * (0.25 * k).floor();
    if q == 0.0 {
        (s, c)
    } else if q == 1.0 {
        (c, -s)
    } else if q == 2.0 {
        (-s, -c)
    } else {
        (-c, s)
    }
}

/// Two independent standard normals from one stream (Box–Muller: exactly Gaussian, not an
/// approximation by sums of uniforms).
#[inline(always)]
pub fn normal_pair(state: &mut u64) -> (f64, f64) {
    normal_pair_of(state)
}

/// [`normal_pair`] in precision `R`: two uniforms of the stream either way, so a stream stays in
/// step across precisions. The uniforms of the two precisions differ by at most δ = 2⁻²⁴, so the
/// radii `√(−2 ln u₁)` differ by at most δ / (u₁ √(−2 ln u₁)) and the angles by 2πδ: below 5·10⁻⁶
/// for 2⁻⁸ ≤ u₁ ≤ 1 − 2⁻¹⁰ (99.5 % of draws), at most 2·10⁻⁴ at either end (u₁ → 1, where the radius
/// is near 0, and u₁ → 0, the tail: f32 radii end at 5.8, u₁ ≥ 2⁻²⁴).
#[inline(always)]
pub fn normal_pair_of<R: Real>(state: &mut u64) -> (R, R) {
    let u1 = R::uniform(state);
    let u2 = R::uniform(state);
    let r = (R::of(-2.0) * u1.ln_fast()).sqrt();
    let (s, c) = u2.sincos_turns();
    (r * c, r * s)
}

/// [`normal_pair`] for the first `n` streams of `states`, into `a` and `b`: the same values,
/// computed in passes over all the streams (the uniforms, then the radii, then the angles), so
/// that the core overlaps many streams' long dependent chains (the `ln` and `sin`/`cos` Horner
/// polynomials) instead of the one or two of a single stream.
#[inline(always)]
pub fn normal_pairs<R: Real, const N: usize>(states: &mut [u64; N], n: usize, a: &mut [R; N], b: &mut [R; N]) {
    let n = n.min(N);
    let mut u2 = [R::zero(); N];
    let mut r = [R::zero(); N];
    for l in 0..n {
        r[l] = R::uniform(&mut states[l]);
        u2[l] = R::uniform(&mut states[l]);
    }
    for v in r[..n].iter_mut() {
        *v = (R::of(-2.0) * v.ln_fast()).sqrt();
    }
    for l in 0..n {
        let (s, c) = u2[l].sincos_turns();
        a[l] = r[l] * c;
        b[l] = r[l] * s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_pairs_equal_single_pairs() {
        let mut one: [u64; 64] = std::array::from_fn(|i| stream_state(5, i as u64));
        let mut many = one;
        for n in [64, 40, 8, 0] {
            let (mut a, mut b) = ([9.0f64; 64], [9.0f64; 64]);
            normal_pairs(&mut many, n, &mut a, &mut b);
            for l in 0..64 {
                if l < n {
                    let (x, y) = normal_pair(&mut one[l]);
                    assert_eq!((a[l].to_bits(), b[l].to_bits()), (x.to_bits(), y.to_bits()), "lane {l} of {n}");
                } else {
                    assert_eq!((a[l], b[l]), (9.0, 9.0), "lane {l} beyond {n} untouched");
                }
            }
            assert_eq!(one, many, "the streams advanced alike");
        }
    }

    #[test]
    fn float32_draws_are_the_float64_draws_to_float32_resolution() {
        // the batched f32 pairs equal the single ones bit for bit, like the f64 ones
        let mut one: [u64; 64] = std::array::from_fn(|i| stream_state(8, i as u64));
        let mut many = one;
        let (mut a, mut b) = ([0f32; 64], [0f32; 64]);
        normal_pairs(&mut many, 64, &mut a, &mut b);
        for l in 0..64 {
            let (x, y) = normal_pair_of::<f32>(&mut one[l]);
            assert_eq!((a[l].to_bits(), b[l].to_bits()), (x.to_bits(), y.to_bits()), "lane {l}");
        }
        // the same stream in both precisions: the uniforms differ by at most 2^-24, the normals
        // within the bound `normal_pair_of` states, plus a few float32 roundings (1e-6 covers
        // ln's, sincos' and the products' at |ξ| < 6)
        let (mut s64, mut s32) = (stream_state(9, 1), stream_state(9, 1));
        let d = 2f64.powi(-24);
        for _ in 0..200_000 {
            let u = next_uniform(&mut s64.clone());
            let v = next_uniform_f32(&mut s32.clone());
            assert!((u - v as f64).abs() <= d, "{u} {v}");
            let (x, y) = normal_pair(&mut s64);
            let (p, q) = normal_pair_of::<f32>(&mut s32);
            let r = (x * x + y * y).sqrt();
            let bound = d / (u * r.max(1e-300)) + std::f64::consts::TAU * d * r + 1e-6;
            assert!((x - p as f64).abs() <= bound && (y - q as f64).abs() <= bound, "u1 {u}: {x} {y} vs {p} {q}");
        }
        assert_eq!(s64, s32, "both precisions consume the stream alike");
    }

    #[test]
    fn float32_ln_and_sincos_match_std() {
        let mut st = stream_state(1, 3);
        for _ in 0..100_000 {
            let u = next_uniform_f32(&mut st);
            assert!(u > 0.0 && u < 1.0);
            let (a, b) = (ln_f32(u) as f64, (u as f64).ln());
            // 3e-7 relative: a few float32 roundings of the reduction and the series
            assert!((a - b).abs() <= 3e-7 * b.abs().max(1e-3), "ln({u}) = {a} vs {b}");
        }
        for i in 0..=100_000 {
            let t = i as f32 / 100_000.0;
            let (s, c) = sincos_turns_f32(t);
            let th = std::f64::consts::TAU * t as f64;
            assert!((s as f64 - th.sin()).abs() < 3e-7 && (c as f64 - th.cos()).abs() < 3e-7, "t = {t}");
        }
    }

    #[test]
    fn u53_conversion_equals_the_cast() {
        let mut st = stream_state(11, 0);
        let edges = [0, 1, 2, (1 << 32) - 1, 1 << 32, (1 << 32) + 1, (1 << 52) - 1, 1 << 52, (1 << 53) - 1];
        let random = (0..100_000).map(|_| {
            st = st.wrapping_add(GAMMA);
            mix64(st) >> 11
        });
        for b in edges.into_iter().chain(random) {
            assert_eq!(u53_to_f64(b).to_bits(), (b as f64).to_bits(), "{b}");
        }
    }

    #[test]
    fn rewinding_repeats_the_pairs() {
        let mut s = stream_state(3, 4);
        let first: Vec<_> = (0..5).map(|_| normal_pair(&mut s)).collect();
        rewind_pairs(&mut s, 5);
        let again: Vec<_> = (0..5).map(|_| normal_pair(&mut s)).collect();
        assert_eq!(first, again);
    }

    #[test]
    // Deliberate test inputs: points near 1/√2 and √2, the edges of ln's range reduction.
    #[allow(clippy::approx_constant)]
    fn ln_matches_std() {
        let mut st = stream_state(1, 2);
        for _ in 0..100_000 {
            let u = next_uniform(&mut st);
            assert!(u > 0.0 && u < 1.0);
            let (a, b) = (ln(u), u.ln());
            assert!((a - b).abs() <= 2e-15 * b.abs(), "ln({u}) = {a} vs {b}");
        }
        for x in [1e-300, 1e-16, 0.5, 0.70710678, 0.7071068, 1.0, 1.4142135, 2.0, 1e10] {
            assert!((ln(x) - x.ln()).abs() <= 1e-15 * x.ln().abs().max(1.0), "{x}");
        }
    }

    #[test]
    fn sincos_matches_std() {
        for i in 0..=100_000 {
            let t = i as f64 / 100_000.0;
            let (s, c) = sincos_turns(t);
            let th = std::f64::consts::TAU * t;
            assert!((s - th.sin()).abs() < 1e-15 && (c - th.cos()).abs() < 1e-15, "t = {t}");
        }
    }

    #[test]
    fn normals_are_standard_gaussian() {
        // 1e6 draws: the standard errors of the mean, variance and kurtosis are 1e-3, 1.4e-3 and
        // 2.4e-3·24^½ ≈ 5e-3; assert at ~4 standard errors.
        let mut st = stream_state(42, 0);
        let n = 1_000_000;
        let (mut s1, mut s2, mut s4, mut tail) = (0.0, 0.0, 0.0, 0usize);
        let mut corr = 0.0;
        for _ in 0..n / 2 {
            let (a, b) = normal_pair(&mut st);
            for v in [a, b] {
                s1 += v;
                s2 += v * v;
                s4 += v * v * v * v;
                if v.abs() > 3.0 {
                    tail += 1;
                }
            }
            corr += a * b;
        }
        let nf = n as f64;
        let mean = s1 / nf;
        let var = s2 / nf - mean * mean;
        let kurt = s4 / nf / (var * var);
        assert!(mean.abs() < 4e-3, "mean {mean}");
        assert!((var - 1.0).abs() < 6e-3, "var {var}");
        assert!((kurt - 3.0).abs() < 0.04, "kurtosis {kurt}");
        assert!((corr / (nf / 2.0)).abs() < 6e-3, "pair correlation");
        // P(|x| > 3) = 0.0026998: 2700 ± 52 expected in 1e6 draws; ±5σ.
        assert!((tail as f64 - 2699.8).abs() < 260.0, "tail count {tail}");
    }

    #[test]
    fn streams_differ_by_seed_and_index() {
        let a = stream_state(7, 0);
        let b = stream_state(7, 1);
        let c = stream_state(9, 0);
        assert!(a != b && a != c && b != c);
        assert_eq!(stream_state(7, 1), stream_state(8, 0), "stream = seed + index, as documented");
    }
}
