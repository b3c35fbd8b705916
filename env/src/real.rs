//! The float type the physics is computed in: `f64` (reference runs) or `f32` (`sim.precision =
//! "f32"`: eight lanes per AVX2 register instead of four, half the state per car).
//!
//! The physics ([`crate::model`], the road filter, the Wk filter and the batched kernel) is
//! written once, generic over [`Real`]; what differs per type is only the conversions and the
//! random numbers' math ([`crate::rng`]: a uniform with as many random bits as the type holds
//! and `ln`/`sin`/`cos` polynomials as long as the type's precision needs). In `f64` every function
//! computes exactly the operations it computed before it was generic, so f64 results are
//! unchanged to the bit.

use crate::rng;
use std::fmt::Debug;
use std::ops::{AddAssign, MulAssign, SubAssign};

/// A float type the physics runs in. Implemented for `f64` and `f32`.
pub trait Real:
    num_traits::Float + Default + Debug + Send + Sync + 'static + AddAssign + SubAssign + MulAssign
{
    /// `"f64"` or `"f32"`, as the config key `sim.precision` spells it.
    const NAME: &'static str;
    /// `v` rounded to this type (exact for `f64`).
    fn of(v: f64) -> Self;
    /// The value as `f64` (exact).
    fn wide(self) -> f64;
    /// `v` as this type (exact).
    fn of_f32(v: f32) -> Self;
    /// The value rounded to `f32` (exact for `f32`).
    fn narrow(self) -> f32;
    /// Advances a SplitMix64 stream by one draw and returns a uniform in the open interval (0, 1)
    /// with as many random bits as the type holds exactly (53 or 23).
    fn uniform(state: &mut u64) -> Self;
    /// Natural logarithm of a normal number `x > 0`, branch-free, within a few ulps.
    fn ln_fast(self) -> Self;
    /// `(sin 2πt, cos 2πt)` for `t` in [0, 1], branch-free, within a few ulps.
    fn sincos_turns(self) -> (Self, Self);
}

impl Real for f64 {
    const NAME: &'static str = "f64";
    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self
    }
    #[inline(always)]
    fn of_f32(v: f32) -> Self {
        v as f64
    }
    #[inline(always)]
    fn narrow(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn uniform(state: &mut u64) -> Self {
        rng::next_uniform(state)
    }
    #[inline(always)]
    fn ln_fast(self) -> Self {
        rng::ln(self)
    }
    #[inline(always)]
    fn sincos_turns(self) -> (Self, Self) {
        rng::sincos_turns(self)
    }
}

impl Real for f32 {
    const NAME: &'static str = "f32";
    #[inline(always)]
    fn of(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn of_f32(v: f32) -> Self {
        v
    }
    #[inline(always)]
    fn narrow(self) -> f32 {
        self
    }
    #[inline(always)]
    fn uniform(state: &mut u64) -> Self {
        rng::next_uniform_f32(state)
    }
    #[inline(always)]
    fn ln_fast(self) -> Self {
        rng::ln_f32(self)
    }
    #[inline(always)]
    fn sincos_turns(self) -> (Self, Self) {
        rng::sincos_turns_f32(self)
    }
}
