//! Per-car random streams that vectorise: SplitMix64 counters and an exact Box–Muller transform
//! built on branch-free `ln`/`sin`/`cos` polynomials (the library versions are opaque calls that
//! keep the batched loop scalar).
//!
//! Each car owns one `u64` state; `seed + car_index` selects the stream, so a car's road does not
//! depend on how many cars run beside it or on the thread that steps it.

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
fn horner<const K: usize>(x: f64, c: &[f64; K]) -> f64 {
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

/// Two independent standard normals from one stream (Box–Muller: exactly Gaussian, not an
/// approximation by sums of uniforms).
#[inline(always)]
pub fn normal_pair(state: &mut u64) -> (f64, f64) {
    let u1 = next_uniform(state);
    let u2 = next_uniform(state);
    let r = (-2.0 * ln(u1)).sqrt();
    let (s, c) = sincos_turns(u2);
    (r * c, r * s)
}

/// [`normal_pair`] for the first `n` streams of `states`, into `a` and `b`: the same values,
/// computed in passes over all the streams (the uniforms, then the radii, then the angles), so
/// that the core overlaps many streams' long dependent chains (the `ln` and `sin`/`cos` Horner
/// polynomials) instead of the one or two of a single stream.
#[inline(always)]
pub fn normal_pairs<const N: usize>(states: &mut [u64; N], n: usize, a: &mut [f64; N], b: &mut [f64; N]) {
    let n = n.min(N);
    let mut u2 = [0.0; N];
    let mut r = [0.0; N];
    for l in 0..n {
        r[l] = next_uniform(&mut states[l]);
        u2[l] = next_uniform(&mut states[l]);
    }
    for v in r[..n].iter_mut() {
        *v = (-2.0 * ln(*v)).sqrt();
    }
    for l in 0..n {
        let (s, c) = sincos_turns(u2[l]);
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
            let (mut a, mut b) = ([9.0; 64], [9.0; 64]);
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
