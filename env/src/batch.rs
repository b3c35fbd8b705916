//! `BatchEnv`: N half cars stepped together.
//!
//! ## Description
//! Each car is docs/src/model.md's 5-DOF half car with a passenger seat on its own ISO 8608 random road
//! (stream `seed + car_index`), or on any road of docs/src/model.md §10 (`road.source`: flat, a CSV
//! profile, an OpenCRG file; events; a speed profile; [`crate::road::course`]), with a
//! unilateral tyre and bump stops by default. One `step` holds the action for a control period of `sim.substeps`
//! RK4 steps of `sim.dt`, then reports observations, reward and flags.
//!
//! ## Observation (float32, each channel divided by its passive RMS: O(1) values)
//! | preset | channels |
//! |---|---|
//! | `paper` | body acceleration z̈_b (m/s²) |
//! | `sensors` | z̈_b (m/s²), θ̈ (rad/s²), z̈_p (m/s²), d_f, d_r (m), ḋ_f, ḋ_r (m/s), front/rear body-corner velocity ż_b ± (a, b) θ̇ (m/s) |
//! | `full` | the 12 states `[z_p, z_b, θ, z_uf, z_ur, ż_p, ż_b, θ̇, ż_uf, ż_ur, q_f, q_r]` (SI) |
//! | `preview` | `sensors`, then `road_ahead_0..K−1`: the road the front wheel meets in `i·P/K` s (P = `road.preview`; `road_ahead_0` = q_f; in `(i/K)²·P` s with `road.preview_spacing = "quadratic"`), then `road_rear_0..K−1`: the road the rear wheel meets in `i·(L/V)/K` s (`road_rear_0` = q_r); K = `road.preview_samples`, m |
//! | `full_preview` | the 10 mechanical states `[z_p, z_b, θ, z_uf, z_ur, ż_p, ż_b, θ̇, ż_uf, ż_ur]`, then the 2K road channels of `preview` |
//! | `preview_state` | the 10 mechanical states, then `road_0..`: every front-road sample from the look-ahead horizon (`road_0`) back to the one behind the rear wheel, one per physics step, m |
//!
//! Road channels are scaled by the road's stationary RMS; samples between two physics steps are
//! interpolated linearly, like the delayed rear road. The preview presets need
//! `road.rear = "delayed"`; with `road.preview = 0` the `road_ahead_i` all equal q_f.
//!
//! The physical value is `obs × scale` ([`EnvSpec::obs_scales`]); accelerations are those at the
//! end of the step under the action just applied.
//!
//! ## Action
//! `[front, rear]` in [−1, 1] (clipped; NaN/inf rejected): a force `a·max_force` (`active`), an
//! average damping in [c_min, c_max] (`semi_active`), or ignored (`passive`).
//!
//! ## Reward
//! `−J(t)` of docs/src/model.md §6 averaged over the control period's physics steps (J = 1 on average for
//! the linear passive car). The step on which a car diverges (terminates) instead pays
//! `−DIVERGED_COST` (100, the GA's J of a diverged car) for itself and every control period the
//! episode had left: crashing now returns less than driving on to the end at any cost below 100
//! per control period (100 times the passive car's), so that no agent is paid to crash — rewards
//! are negative, and without the penalty the steps a crash skips would be a gain.
//!
//! ## Starting state
//! Road drawn from its stationary distribution, car at rest in static equilibrium on it.
//!
//! ## Episode end
//! Truncated after `sim.duration`; terminated when a state is non-finite or a displacement exceeds
//! 0.5 m from where the car would rest on the road under it (the wheels from the road under them,
//! body and seat from the road's height at the CG). Autoreset `NEXT_STEP` (see `halfcar_protocol::vecenv`).
//!
//! ## Arguments
//! A [`Config`], the number of cars, and the seed given to `reset`.
//!
//! ## Version history
//! * v0: initial release.
//! * v1: docs/src/model.md §10: unilateral tyre and bump stops (defaults), road sources, events and speed
//!   profiles, the transient metrics; divergence measured from the road under the car.
//! * v2: the terminating step of a diverged car pays [`DIVERGED_COST`] per control period left
//!   (before: its own, often non-finite, −J).
//! * v3: `sim.precision` (f32 by default, f64 for reference runs): the kernel generic over its
//!   float type ([`crate::real`]); f64 computes what v2 computed, bit for bit.

// Index loops over structure-of-arrays lanes are the vectorised form; iterator rewrites would not be clearer.
#![allow(clippy::needless_range_loop)]

use crate::damper::{stepper_angle_deg, SemiActiveMap};
use crate::linear::{PassiveReference, StateSpace};
use crate::metrics::{WkFilter, METRIC_NAMES};
use crate::model::{
    derivatives, fast_max, rk4_combine, static_equilibrium, static_tyre_loads, Plant, StrutInput, STATE_NAMES,
};
use crate::params::{Config, ControlMode, ObservationPreset, Precision, RearRoad, RoadSource};
use crate::real::Real;
use crate::rng;
use crate::road::{history_len, rear_delay_steps, rng_start, start, Course, RoadFilter};
use crate::team::Team;
use halfcar_protocol::{
    check_actions_finite, check_step_buffers_with, CarState, EnvError, EnvSpec, Metrics, StepBuffers, VecEnv,
};
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::cell::RefCell;
use std::sync::Arc;
use std::sync::Mutex;

/// Cars per tile. The kernel is written lane by lane over a tile; LLVM vectorises the lane loops.
/// A tile (~24 KB of state: 48 per-car arrays of f64) fits L1, and 64 independent lanes give the
/// out-of-order core enough independent chains to overlap RK4's dependent stages (8-lane tiles: 13.1 M car-steps/s per
/// thread against 16.7 M for 64 lanes, best-of loop at N = 64 on the loaded development VM).
pub const LANES: usize = 64;
/// Tiles per parallel work item (256 cars): the grain of the rayon split.
const TILES_PER_CHUNK: usize = 4;
/// Cars per parallel work item.
pub const CHUNK_CARS: usize = LANES * TILES_PER_CHUNK;
/// Displacement beyond which an episode terminates, m.
pub const DIVERGENCE_LIMIT: f64 = 0.5;

/// The cost per control period of a car that diverged: the terminating step's reward is
/// `−DIVERGED_COST × (control periods left in the episode, this one included)`; also the J the
/// GA scores a diverged car with (`halfcar_trainer::train::DIVERGED_J`).
pub const DIVERGED_COST: f64 = 100.0;

/// One value per lane of a tile, in the kernel's precision `R`.
type L<R> = [R; LANES];
/// Physics steps an f32 tile sums in f32 before it adds the block to its f64 totals: the block's
/// relative rounding error stays below 64 float32 ulps (4·10⁻⁶, and ~√64 ulps typically), where
/// summing an episode of 10⁷ samples in f32 would lose every digit.
const FLUSH: u32 = 64;

/// The sums over an episode's samples behind the metrics, one lane array per quantity: of the 7
/// outputs and their squares, J, a_w², lift-off, the forces' squares, the stepper angles, the
/// sample count, a_w⁴ (VDV) and bump-stop contact.
#[derive(Clone, Debug)]
struct Sums<T> {
    sum: [[T; LANES]; 7],
    sumsq: [[T; LANES]; 7],
    j_sum: [T; LANES],
    aw_sq: [T; LANES],
    liftoff: [T; LANES],
    fsq_f: [T; LANES],
    fsq_r: [T; LANES],
    ang_sum_f: [T; LANES],
    ang_sum_r: [T; LANES],
    samples: [T; LANES],
    vdv4: [T; LANES],
    stops: [T; LANES],
}

impl<T: Real> Sums<T> {
    fn zero() -> Self {
        let z = [T::zero(); LANES];
        Self {
            sum: [z; 7],
            sumsq: [z; 7],
            j_sum: z,
            aw_sq: z,
            liftoff: z,
            fsq_f: z,
            fsq_r: z,
            ang_sum_f: z,
            ang_sum_r: z,
            samples: z,
            vdv4: z,
            stops: z,
        }
    }

    /// Every lane array, in a fixed order.
    fn arrays_mut(&mut self) -> impl Iterator<Item = &mut [T; LANES]> {
        self.sum.iter_mut().chain(&mut self.sumsq).chain([
            &mut self.j_sum,
            &mut self.aw_sq,
            &mut self.liftoff,
            &mut self.fsq_f,
            &mut self.fsq_r,
            &mut self.ang_sum_f,
            &mut self.ang_sum_r,
            &mut self.samples,
            &mut self.vdv4,
            &mut self.stops,
        ])
    }

    fn clear_lane(&mut self, l: usize) {
        for a in self.arrays_mut() {
            a[l] = T::zero();
        }
    }
}

/// Zeros in precision `R`.
#[inline(always)]
fn zeros<R: Real>() -> L<R> {
    [R::zero(); LANES]
}

/// Per-tile state, structure of arrays over `LANES` cars, in precision `R`, with f64 totals of the
/// metric sums in f32 ([`Lanes`]).
#[derive(Clone, Debug)]
struct Tile<R> {
    x: [L<R>; 10],
    qf: L<R>,
    qr: L<R>,
    rng: [u64; LANES],
    wk: [L<R>; 8],
    // outputs at the current state
    acc_b: L<R>,
    acc_th: L<R>,
    acc_p: L<R>,
    // physics steps since the episode started
    steps: [u32; LANES],
    pending: [bool; LANES],
    // the sums behind the metrics (warm-up excluded), in `R`; in f32 the running block of at most
    // `FLUSH` physics steps, whose values [`Lanes::flush`] adds to the f64 `totals`
    sums: Sums<R>,
    totals: Option<Box<Sums<f64>>>,
    unflushed: u32,
    peak: L<R>,
    // transient metrics (docs/src/model.md §10; their sums, Σ a_w⁴ and the steps beyond a travel limit, are
    // in `sums`): peak |body, pitch, passenger acceleration|, max |travel| front/rear, max dynamic
    // tyre force front/rear, MTVV's running mean square (from the episode start) and its maximum
    acc_peak: [L<R>; 3],
    travel_max: [L<R>; 2],
    tyre_max: [L<R>; 2],
    mtvv_run: L<R>,
    mtvv_max: L<R>,
    /// front-road history for the delayed rear road: `hist_len` slots, ring indexed by `pos`
    hist: Vec<L<R>>,
}

impl<R: Lanes> Tile<R> {
    fn new(hist_len: usize) -> Self {
        let z = zeros::<R>();
        Self {
            x: [z; 10],
            qf: z,
            qr: z,
            rng: [0; LANES],
            wk: [z; 8],
            acc_b: z,
            acc_th: z,
            acc_p: z,
            steps: [0; LANES],
            pending: [false; LANES],
            sums: Sums::zero(),
            totals: R::blocked().then(|| Box::new(Sums::zero())),
            unflushed: 0,
            peak: z,
            acc_peak: [z; 3],
            travel_max: [z; 2],
            tyre_max: [[R::neg_infinity(); LANES]; 2],
            mtvv_run: z,
            mtvv_max: z,
            hist: vec![z; hist_len],
        }
    }

    fn clear_metrics(&mut self, l: usize) {
        self.sums.clear_lane(l);
        if let Some(t) = &mut self.totals {
            t.clear_lane(l);
        }
        for a in self.acc_peak.iter_mut().chain(&mut self.travel_max).chain([&mut self.peak, &mut self.mtvv_max]) {
            a[l] = R::zero();
        }
        for a in &mut self.tyre_max {
            a[l] = R::neg_infinity();
        }
    }
}

/// A tile's inputs for one step (from the actions and the control mode), held over its
/// physics steps. Not part of [`Tile`]: a step writes them before it reads them, so they live in
/// one scratch block per thread ([`Scratch`]) that stays in L1 instead of travelling with each
/// tile's state.
#[derive(Clone, Debug)]
struct Held<R> {
    u_f: L<R>,
    u_r: L<R>,
    cef: L<R>,
    ccf: L<R>,
    cer: L<R>,
    ccr: L<R>,
    ang_f: L<R>,
    ang_r: L<R>,
    /// 1 for a car that steps this call, 0 for one waiting for autoreset (lanes past a partial
    /// tile's cars are neither written nor read)
    live: L<R>,
}

/// A thread's scratch for the step of one chunk: the inputs of each of its tiles, and the
/// observations of a tile, channel-major, before [`transpose_rows`] writes them as rows.
#[derive(Clone, Debug)]
struct Scratch<R> {
    held: [Held<R>; TILES_PER_CHUNK],
    obs: ObsBlock,
}

/// Channel-major scratch for a tile's observations (`sensors` and `full`).
type ObsBlock = [[f32; LANES]; 12];

/// Constants of the hot loop, copied by value, in the kernel's precision `R`.
#[derive(Clone, Copy, Debug)]
struct Kernel<R> {
    plant: Plant<R>,
    road: RoadFilter<R>,
    delayed: bool,
    delay: (usize, f64),
    /// `delay.1` in precision `R`
    delay_frac: R,
    /// physics steps the front-road horizon runs ahead of the front wheel (`road.preview`)
    lead: usize,
    hist_len: usize,
    h: R,
    mult: [R; 7],
    wk: WkFilter<R>,
    warmup: u32,
    episode_phys: u32,
    static_f: R,
    static_r: R,
    substeps: usize,
    /// the road has a random part (`road.source = "iso8608"`)
    random: bool,
    /// the road has a deterministic part (a file, a flat road's events), read from the course
    det: bool,
    /// a speed profile: the random road's AR step, the rear lag and the pitch moment per step
    profile: bool,
    /// the last row of the course's tables
    last: usize,
    /// MTVV's running mean square: `e^{−Δt/τ}` and `Δt/τ`, τ = 1 s
    mtvv_decay: R,
    mtvv_gain: R,
    /// `sim.metrics`: the lane loop updates the Wk filter and the metric sums and maxima
    metrics: bool,
}

/// Advances every lane of a chunk's tiles by one control period; writes each tile's mean cost per
/// lane.
///
/// The kernel's `mul_add`s are one instruction on a CPU with FMA and a library call without it,
/// so a build for a target without FMA (plain x86-64, what `cargo install` and most packagers
/// use) runs the kernel compiled for AVX2 + FMA when the CPU has them: the same IEEE operations,
/// hence the same bits, at the speed of an `x86-64-v3` build (the software fallback steps ~15×
/// slower).
///
/// One call advances a chunk's tiles (tile `i` has inputs `u[i]` and cars `i·LANES..` of the
/// chunk's `cars`), so that the hot loop's constants are broadcast into vectors (and, past the
/// 32 registers, onto the stack) once per chunk instead of once per tile: that prologue was ~12 %
/// of a per-tile call (perf, f32, 1024 cars). A full tile runs with the lane count a constant:
/// LLVM's lane loops with a run-time count cost the 4096-car f32 step 8-10 %.
#[inline(never)]
fn advance_tiles<R: Lanes>(
    tiles: &mut [Tile<R>],
    u: &[Held<R>],
    k: &Kernel<R>,
    c: &Course,
    pos: usize,
    cars: usize,
    cost: &mut [L<R>],
) {
    #[cfg(all(target_arch = "x86_64", not(target_feature = "fma")))]
    if std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports both features the function is compiled for.
        return unsafe { advance_tiles_avx2_fma(tiles, u, k, c, pos, cars, cost) };
    }
    advance_tiles_body(tiles, u, k, c, pos, cars, cost)
}

/// [`advance_tiles`] compiled for AVX2 + FMA.
#[cfg(all(target_arch = "x86_64", not(target_feature = "fma")))]
#[target_feature(enable = "avx2,fma")]
unsafe fn advance_tiles_avx2_fma<R: Lanes>(
    tiles: &mut [Tile<R>],
    u: &[Held<R>],
    k: &Kernel<R>,
    c: &Course,
    pos: usize,
    cars: usize,
    cost: &mut [L<R>],
) {
    advance_tiles_body(tiles, u, k, c, pos, cars, cost)
}

#[inline(always)]
fn advance_tiles_body<R: Lanes>(
    tiles: &mut [Tile<R>],
    u: &[Held<R>],
    k: &Kernel<R>,
    c: &Course,
    pos: usize,
    cars: usize,
    cost: &mut [L<R>],
) {
    // `sim.metrics` as a compile-time flag: a run-time branch inside the lane loop kept LLVM
    // from vectorising it
    for (i, ((t, u), cost)) in tiles.iter_mut().zip(u).zip(cost).enumerate() {
        let lanes = cars.saturating_sub(i * LANES).min(LANES);
        match (lanes == LANES, k.metrics) {
            (true, true) => advance_tile_body::<R, true>(t, u, k, c, pos, LANES, cost),
            (true, false) => advance_tile_body::<R, false>(t, u, k, c, pos, LANES, cost),
            (false, true) => advance_tile_body::<R, true>(t, u, k, c, pos, lanes, cost),
            (false, false) => advance_tile_body::<R, false>(t, u, k, c, pos, lanes, cost),
        }
    }
}

/// The road under each lane's wheels after physics step `s` of this control period: the
/// random part (exact AR(1) step in time, or in each step's distance under a speed profile; the
/// delayed rear road reads the front history) plus the course's deterministic part.
#[inline(always)]
fn advance_road<R: Real>(
    t: &mut Tile<R>,
    k: &Kernel<R>,
    c: &Course,
    pos: usize,
    s: usize,
    lanes: usize,
    mom: &mut L<R>,
) -> (L<R>, L<R>) {
    // each lane's row in the course's tables (its physics steps since the episode started) and
    // the pitch moment held over the step
    let mut rows = [0u32; LANES];
    if k.det || k.profile {
        for l in 0..lanes {
            rows[l] = t.steps[l].min(k.last as u32 - 1);
        }
    }
    // the common case: every lane of the tile on the same row (cars that started together and
    // none reset since), so each table is read once and broadcast instead of gathered per lane
    // (the same values: bit for bit either way)
    let common = (k.det || k.profile) && rows[..lanes].iter().all(|&r| r == rows[0]);
    if k.profile {
        if common {
            *mom = [R::of(c.moment[rows[0] as usize]); LANES];
        } else {
            for l in 0..lanes {
                mom[l] = R::of(c.moment[rows[l] as usize]);
            }
        }
    }
    let row = |_: &Tile<R>, l: usize| rows[l] as usize;
    let mut qf1 = zeros::<R>();
    let mut qr1 = zeros::<R>();
    if k.random {
        let mut n1 = zeros::<R>();
        let mut n2 = zeros::<R>();
        rng::normal_pairs(&mut t.rng, lanes, &mut n1, &mut n2);
        if k.delayed {
            // the newest sample is the look-ahead horizon, `lead` steps ahead of the front wheel;
            // hist_len = lead + the rear wheel's largest lag + 2, so every index is in range
            let newest = (pos + s + 1) % k.hist_len;
            let prev = (pos + s) % k.hist_len;
            let mut horizon = zeros::<R>();
            if k.profile && common {
                let (phi, inn) = c.ar[rows[0] as usize];
                let (phi, inn) = (R::of(phi), R::of(inn));
                for l in 0..lanes {
                    horizon[l] = phi.mul_add(t.hist[prev][l], inn * n1[l]);
                }
            } else if k.profile {
                for l in 0..lanes {
                    let (phi, inn) = c.ar[row(t, l)];
                    horizon[l] = R::of(phi).mul_add(t.hist[prev][l], R::of(inn) * n1[l]);
                }
            } else {
                for l in 0..lanes {
                    horizon[l] = k.road.next(t.hist[prev][l], n1[l]);
                }
            }
            t.hist[newest] = horizon;
            let hl = k.hist_len;
            let front = (newest + hl - k.lead) % hl;
            qf1 = t.hist[front];
            if k.profile && common {
                // every lane's rear wheel at the same lag: two history rows
                let (lag, frac) = c.lag[rows[0] as usize + 1];
                let frac = R::of(frac);
                let a = front + hl - lag;
                let a = if a >= hl { a - hl } else { a };
                let b = if a == 0 { hl - 1 } else { a - 1 };
                let (ha, hb) = (&t.hist[a], &t.hist[b]);
                for l in 0..lanes {
                    qr1[l] = (R::one() - frac) * ha[l] + frac * hb[l];
                }
            } else if k.profile {
                // each lane's rear wheel where the course puts it after this step
                for l in 0..lanes {
                    let (lag, frac) = c.lag[row(t, l) + 1];
                    let frac = R::of(frac);
                    // (front − lag) and one older, modulo hl: lag ≤ hl − 2 and front < hl, so one
                    // conditional subtraction each (an integer division per lane cost ~40 %)
                    let a = front + hl - lag;
                    let a = if a >= hl { a - hl } else { a };
                    let b = if a == 0 { hl - 1 } else { a - 1 };
                    qr1[l] = (R::one() - frac) * t.hist[a][l] + frac * t.hist[b][l];
                }
            } else {
                let rear_a = (front + hl - k.delay.0) % hl;
                let rear_b = (front + hl - k.delay.0 - 1) % hl;
                let (a, b) = (&t.hist[rear_a], &t.hist[rear_b]);
                let frac = k.delay_frac;
                for l in 0..lanes {
                    qr1[l] = (R::one() - frac) * a[l] + frac * b[l];
                }
            }
        } else if k.profile && common {
            let (phi, inn) = c.ar[rows[0] as usize];
            let (phi, inn) = (R::of(phi), R::of(inn));
            for l in 0..lanes {
                qf1[l] = phi.mul_add(t.qf[l], inn * n1[l]);
                qr1[l] = phi.mul_add(t.qr[l], inn * n2[l]);
            }
        } else if k.profile {
            for l in 0..lanes {
                let (phi, inn) = c.ar[row(t, l)];
                let (phi, inn) = (R::of(phi), R::of(inn));
                qf1[l] = phi.mul_add(t.qf[l], inn * n1[l]);
                qr1[l] = phi.mul_add(t.qr[l], inn * n2[l]);
            }
        } else {
            for l in 0..lanes {
                qf1[l] = k.road.next(t.qf[l], n1[l]);
                qr1[l] = k.road.next(t.qr[l], n2[l]);
            }
        }
    }
    if k.det && common {
        let i = rows[0] as usize + 1;
        let (df, dr) = (R::of(c.det_f[i]), R::of(c.det_r[i]));
        for l in 0..lanes {
            qf1[l] += df;
            qr1[l] += dr;
        }
    } else if k.det {
        for l in 0..lanes {
            let i = row(t, l) + 1;
            qf1[l] += R::of(c.det_f[i]);
            qr1[l] += R::of(c.det_r[i]);
        }
    }
    (qf1, qr1)
}

#[inline(always)]
fn advance_tile_body<R: Lanes, const METRICS: bool>(
    t: &mut Tile<R>,
    u: &Held<R>,
    k: &Kernel<R>,
    c: &Course,
    pos: usize,
    lanes: usize,
    cost: &mut L<R>,
) {
    assert!(lanes <= LANES);
    *cost = zeros();
    let p = k.plant;
    let h = k.h;
    let h2 = R::of(0.5) * h;
    let h6 = h / R::of(6.0);
    let half = R::of(0.5);
    let (zero, neg_inf) = (R::zero(), R::neg_infinity());
    for s in 0..k.substeps {
        // the pitch moment held over the step (0 at constant speed)
        let mut mom = zeros();
        let (qf1, qr1) = advance_road(t, k, c, pos, s, lanes, &mut mom);
        // each lane's weight in the metrics: 0 in the warm-up and for a car waiting for its
        // autoreset. Its own loop: the integer counter in the lane loop below (of another width
        // than f64 or f32) kept LLVM from vectorising that loop (7 M car-steps/s against 19 M)
        let mut weight = zeros::<R>();
        for l in 0..lanes {
            let steps = t.steps[l].wrapping_add(1);
            t.steps[l] = steps;
            weight[l] = if steps > k.warmup { u.live[l] } else { zero };
        }
        for l in 0..lanes {
            let inp = StrutInput {
                u_f: u.u_f[l],
                u_r: u.u_r[l],
                c_ext_f: u.cef[l],
                c_comp_f: u.ccf[l],
                c_ext_r: u.cer[l],
                c_comp_r: u.ccr[l],
                moment: mom[l],
            };
            let x: [R; 10] = std::array::from_fn(|i| t.x[i][l]);
            let (q0f, q0r) = (t.qf[l], t.qr[l]);
            let (q1f, q1r) = (qf1[l], qr1[l]);
            let (qmf, qmr) = (half * (q0f + q1f), half * (q0r + q1r));
            let (k1, _) = derivatives(&x, q0f, q0r, &inp, &p);
            let x2: [R; 10] = std::array::from_fn(|i| h2.mul_add(k1[i], x[i]));
            let (k2, _) = derivatives(&x2, qmf, qmr, &inp, &p);
            let x3: [R; 10] = std::array::from_fn(|i| h2.mul_add(k2[i], x[i]));
            let (k3, _) = derivatives(&x3, qmf, qmr, &inp, &p);
            let x4: [R; 10] = std::array::from_fn(|i| h.mul_add(k3[i], x[i]));
            let (k4, _) = derivatives(&x4, q1f, q1r, &inp, &p);
            let xn: [R; 10] = std::array::from_fn(|i| rk4_combine(x[i], k1[i], k2[i], k3[i], k4[i], h6));
            let (dx, f) = derivatives(&xn, q1f, q1r, &inp, &p);
            for i in 0..10 {
                t.x[i][l] = xn[i];
            }
            t.qf[l] = q1f;
            t.qr[l] = q1r;
            t.acc_b[l] = dx[6];
            t.acc_th[l] = dx[7];
            t.acc_p[l] = dx[5];
            let y = [dx[6], dx[7], dx[5], xn[1] + p.a * xn[2] - xn[3], xn[1] - p.b * xn[2] - xn[4], f.f_tf, f.f_tr];
            let mut j = k.mult[0] * y[0] * y[0];
            for i in 1..7 {
                j = (k.mult[i] * y[i]).mul_add(y[i], j);
            }
            cost[l] += j;
            if !METRICS {
                continue;
            }
            // ISO 2631-1 Wk on the passenger acceleration
            let mut wk: [R; 8] = std::array::from_fn(|i| t.wk[i][l]);
            let aw = k.wk.filter(dx[5], &mut wk);
            for i in 0..8 {
                t.wk[i][l] = wk[i];
            }
            let m = weight[l];
            let sums = &mut t.sums;
            for i in 0..7 {
                let my = m * y[i];
                sums.sum[i][l] += my;
                sums.sumsq[i][l] = my.mul_add(y[i], sums.sumsq[i][l]);
            }
            sums.j_sum[l] += m * j;
            sums.aw_sq[l] += m * aw * aw;
            // a tyre whose dynamic force reaches its static load carries nothing: airborne
            let lift = if f.f_tf >= k.static_f || f.f_tr >= k.static_r { m } else { zero };
            sums.liftoff[l] += lift;
            // transient metrics; a masked sample offers 0 (or −∞) to the maxima, and a
            // non-finite one (a diverged car) is ignored by `fast_max`'s order
            for i in 0..3 {
                t.acc_peak[i][l] = fast_max(y[i].abs() * m, t.acc_peak[i][l]);
            }
            let (df, dr) = (y[3].abs(), y[4].abs());
            t.travel_max[0][l] = fast_max(df * m, t.travel_max[0][l]);
            t.travel_max[1][l] = fast_max(dr * m, t.travel_max[1][l]);
            let on = m > zero;
            t.tyre_max[0][l] = fast_max(if on { f.f_tf } else { neg_inf }, t.tyre_max[0][l]);
            t.tyre_max[1][l] = fast_max(if on { f.f_tr } else { neg_inf }, t.tyre_max[1][l]);
            let aw2 = aw * aw;
            sums.vdv4[l] = (m * aw2).mul_add(aw2, sums.vdv4[l]);
            let run = k.mtvv_decay.mul_add(t.mtvv_run[l], k.mtvv_gain * aw2);
            t.mtvv_run[l] = run;
            t.mtvv_max[l] = fast_max(run * m, t.mtvv_max[l]);
            let hit = (df > p.travel_limit) | (dr > p.travel_limit);
            sums.stops[l] += if hit { m } else { zero };
            sums.fsq_f[l] += m * u.u_f[l] * u.u_f[l];
            sums.fsq_r[l] += m * u.u_r[l] * u.u_r[l];
            let pk = u.u_f[l].abs().max(u.u_r[l].abs()) * m;
            t.peak[l] = t.peak[l].max(pk);
            sums.ang_sum_f[l] += m * u.ang_f[l];
            sums.ang_sum_r[l] += m * u.ang_r[l];
            sums.samples[l] += m;
        }
        if METRICS {
            R::flush(t);
        }
    }
    let inv = R::one() / R::of(k.substeps as f64);
    for c in cost[..lanes].iter_mut() {
        *c *= inv;
    }
}

/// How the batched env turns configuration into channels and inputs.
#[derive(Clone, Debug)]
struct Derived<R> {
    kernel: Kernel<R>,
    semi: SemiActiveMap,
    passive_c: (R, R),
    passive_angle: R,
    inv_scales: Vec<R>,
    /// the road channels' positions in the front-road history (preview presets)
    taps: Vec<Tap>,
    /// the road every car drives, tabulated per physics step (docs/src/model.md §10)
    course: Arc<Course>,
}

/// A road channel: the history sample `lag` steps behind the horizon, interpolated towards the
/// next older one by `frac`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Tap {
    lag: usize,
    frac: f64,
}

impl Tap {
    /// At `lag` steps behind the horizon (≥ 0, float noise rounded away).
    fn at(lag: f64) -> Self {
        let r = lag.round();
        let lag = if (lag - r).abs() < 1e-9 { r } else { lag };
        Self { lag: lag.floor() as usize, frac: lag - lag.floor() }
    }
}

/// The road channels of a preset, as history taps: for `preview` and `full_preview` the K
/// look-ahead then the K wheelbase samples, for `preview_state` every stored sample; empty for the
/// other presets.
fn road_taps(config: &Config) -> Vec<Tap> {
    let dt = config.sim.dt;
    let delay = rear_delay_steps(config.vehicle.wheelbase(), config.road.speed, dt);
    let lead = config.road.lead_steps(dt);
    let k = config.road.preview_samples as usize;
    let d = delay.0 as f64 + delay.1;
    match config.observation {
        ObservationPreset::Preview | ObservationPreset::FullPreview => (0..k)
            .map(|i| Tap::at(lead as f64 * (1.0 - config.road.preview_spacing.fraction(i, k))))
            .chain((0..k).map(|i| Tap::at(lead as f64 + d * (k - i) as f64 / k as f64)))
            .collect(),
        // the last sample only feeds the rear wheel's interpolation
        ObservationPreset::PreviewState => (0..history_len(delay, lead)).map(|j| Tap { lag: j, frac: 0.0 }).collect(),
        _ => vec![],
    }
}

/// N half cars stepped in lockstep; implements [`VecEnv`]. See the module docs. The physics runs
/// in the precision `sim.precision` names ([`Precision`]): one kernel, generic over [`Real`].
#[derive(Clone, Debug)]
pub struct BatchEnv {
    inner: Inner,
}

/// The batch in its precision (one per env, moved only when the env is: the variants' sizes differ
/// by their kernel constants, which is no reason for an indirection).
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
enum Inner {
    F64(Batch<f64>),
    F32(Batch<f32>),
}

/// Evaluates `$body` with `$b` bound to the batch of either precision.
macro_rules! with_batch {
    ($inner:expr, $b:ident => $body:expr) => {
        match $inner {
            Inner::F64($b) => $body,
            Inner::F32($b) => $body,
        }
    };
}

/// The batch in precision `R`.
#[derive(Clone, Debug)]
struct Batch<R> {
    config: Config,
    spec: EnvSpec,
    reference: PassiveReference,
    d: Derived<R>,
    tiles: Vec<Tile<R>>,
    pos: usize,
    is_reset: bool,
}

/// Observation channel names and their passive RMS scales for a preset.
pub fn observation_channels(config: &Config) -> (Vec<String>, Vec<f64>) {
    let ss = StateSpace::normalising(config);
    let p = ss.covariance().expect("passive plant is stable");
    let (a, b) = (config.vehicle.cg_to_front_axle, config.vehicle.cg_to_rear_axle);
    let row = |entries: &[(usize, f64)]| {
        let mut r = DMatrix::zeros(1, 12);
        for &(j, v) in entries {
            r[(0, j)] = v;
        }
        r
    };
    let rms = |r: &DMatrix<f64>| StateSpace::mean_squares(r, &p)[0].sqrt();
    let c_row = |i: usize| ss.c.rows(i, 1).into_owned();
    match config.observation {
        ObservationPreset::Paper => (vec!["body_acc".into()], vec![rms(&c_row(0))]),
        ObservationPreset::Sensors => {
            let rows = [
                ("body_acc", c_row(0)),
                ("pitch_acc", c_row(1)),
                ("passenger_acc", c_row(2)),
                ("front_travel", c_row(3)),
                ("rear_travel", c_row(4)),
                ("front_travel_rate", row(&[(6, 1.0), (7, a), (8, -1.0)])),
                ("rear_travel_rate", row(&[(6, 1.0), (7, -b), (9, -1.0)])),
                ("front_body_velocity", row(&[(6, 1.0), (7, a)])),
                ("rear_body_velocity", row(&[(6, 1.0), (7, -b)])),
            ];
            (rows.iter().map(|r| r.0.to_string()).collect(), rows.iter().map(|r| rms(&r.1)).collect())
        }
        ObservationPreset::Full => {
            (STATE_NAMES.iter().map(|s| s.to_string()).collect(), (0..12).map(|i| p[(i, i)].sqrt()).collect())
        }
        ObservationPreset::Preview | ObservationPreset::FullPreview => {
            // the mechanical channels: the 9 sensors, or the first 10 of `full` (its last two, q_f
            // and q_r, are road_ahead_0 and road_rear_0)
            let (head, base) = match config.observation {
                ObservationPreset::Preview => (9, ObservationPreset::Sensors),
                _ => (10, ObservationPreset::Full),
            };
            let mut c = config.clone();
            c.observation = base;
            let (mut names, mut scales) = observation_channels(&c);
            names.truncate(head);
            scales.truncate(head);
            let k = config.road.preview_samples as usize;
            names.extend((0..k).map(|i| format!("road_ahead_{i}")));
            names.extend((0..k).map(|i| format!("road_rear_{i}")));
            scales.extend(std::iter::repeat_n(p[(10, 10)].sqrt(), 2 * k));
            (names, scales)
        }
        ObservationPreset::PreviewState => {
            let taps = road_taps(config);
            let mut names: Vec<String> = STATE_NAMES[..10].iter().map(|s| s.to_string()).collect();
            names.extend((0..taps.len()).map(|j| format!("road_{j}")));
            let mut scales: Vec<f64> = (0..10).map(|i| p[(i, i)].sqrt()).collect();
            scales.extend(std::iter::repeat_n(p[(10, 10)].sqrt(), taps.len()));
            (names, scales)
        }
    }
}

impl BatchEnv {
    /// A batch of `num_envs` cars (≥ 1) configured by `config` (validated here).
    pub fn new(config: Config, num_envs: usize) -> Result<Self, EnvError> {
        config.validate().map_err(|e| EnvError::Config(e.to_string()))?;
        if num_envs == 0 {
            return Err(EnvError::Config("num_envs = 0 is out of range: at least 1 car".into()));
        }
        let inner = match config.sim.precision {
            Precision::F64 => Inner::F64(Batch::new(config, num_envs)?),
            Precision::F32 => Inner::F32(Batch::new(config, num_envs)?),
        };
        Ok(Self { inner })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        with_batch!(&self.inner, b => &b.config)
    }

    /// The passive reference mean squares used by the cost.
    pub fn reference(&self) -> &PassiveReference {
        with_batch!(&self.inner, b => &b.reference)
    }

    /// The 12-entry state of car `i` (`[mechanical 10, q_f, q_r]`), in f64 (the kernel's values
    /// exactly, in either precision).
    pub fn state(&self, i: usize) -> [f64; 12] {
        with_batch!(&self.inner, b => b.state(i))
    }

    /// `(body, pitch, passenger)` accelerations of car `i` at the end of the last step.
    pub fn accelerations(&self, i: usize) -> [f64; 3] {
        with_batch!(&self.inner, b => b.accelerations(i))
    }

    /// [`VecEnv::reset`] with car `i` on random stream `seed + stream_of(i)` instead of
    /// `seed + i`: several cars can drive the same road (the GA puts a whole generation in one
    /// batch, every individual on the same K roads). `stream_of = |i| i` is `reset`.
    pub fn reset_streams(
        &mut self,
        seed: u64,
        stream_of: &dyn Fn(usize) -> u64,
        obs: &mut [f32],
    ) -> Result<(), EnvError> {
        with_batch!(&mut self.inner, b => b.reset_streams(ObsLayout::Rows, seed, stream_of, obs))
    }

    /// [`BatchEnv::reset_streams`] with the observations in `layout` (of
    /// [`obs_len`]`(layout, num_envs, obs_dim)` values).
    pub fn reset_streams_in(
        &mut self,
        layout: ObsLayout,
        seed: u64,
        stream_of: &dyn Fn(usize) -> u64,
        obs: &mut [f32],
    ) -> Result<(), EnvError> {
        with_batch!(&mut self.inner, b => b.reset_streams(layout, seed, stream_of, obs))
    }

    /// [`VecEnv::step`] with the observations in `layout` (the same values: only where they go
    /// differs).
    pub fn step_in(&mut self, layout: ObsLayout, actions: &[f32], out: StepBuffers<'_>) -> Result<(), EnvError> {
        with_batch!(&mut self.inner, b => b.step(layout, actions, out))
    }
}

impl<R: Lanes> Batch<R> {
    fn new(config: Config, num_envs: usize) -> Result<Self, EnvError> {
        let reference = PassiveReference::new(&config);
        let (obs_names, obs_scales) = observation_channels(&config);
        let sim = &config.sim;
        let delay = rear_delay_steps(config.vehicle.wheelbase(), config.road.speed, sim.dt);
        let random = config.road.source == RoadSource::Iso8608;
        let delayed = config.road.rear == RearRoad::Delayed && random;
        let lead = if delayed { config.road.lead_steps(sim.dt) } else { 0 };
        let episode_phys = sim.episode_steps() * sim.substeps as u64;
        let course = Course::new(&config, (episode_phys + sim.substeps as u64) as usize)
            .map_err(|e| EnvError::Config(e.to_string()))?;
        let profile = config.road.has_profile();
        let hist_len = match (delayed, profile) {
            (false, _) => 1,
            (true, false) => history_len(delay, lead),
            (true, true) => course.hist_len,
        };
        let (static_f, static_r) = static_tyre_loads(&config.vehicle);
        const MTVV_TAU: f64 = 1.0;
        let kernel = Kernel {
            plant: Plant::from_config(&config).to(),
            road: RoadFilter::new(&config.road, sim.dt).to(),
            delayed,
            delay,
            delay_frac: R::of(delay.1),
            lead,
            hist_len,
            h: R::of(sim.dt),
            mult: reference.cost_multipliers(&config.cost.weights).map(R::of),
            wk: WkFilter::new(sim.dt).to(),
            // both below 2^32: `Config::validate` bounds an episode's physics steps
            warmup: sim.warmup_steps() as u32,
            episode_phys: episode_phys as u32,
            static_f: R::of(static_f),
            static_r: R::of(static_r),
            substeps: sim.substeps as usize,
            random,
            det: !course.surface.is_empty(),
            profile,
            last: course.len - 1,
            mtvv_decay: R::of((-sim.dt / MTVV_TAU).exp()),
            mtvv_gain: R::of(sim.dt / MTVV_TAU),
            metrics: sim.metrics,
        };
        let passive_c = config.damper.coefficients();
        let d = Derived {
            kernel,
            semi: SemiActiveMap::new(&config.damper, &config.control),
            passive_c: (R::of(passive_c.0), R::of(passive_c.1)),
            passive_angle: R::of(stepper_angle_deg(0.5 * (passive_c.0 + passive_c.1))),
            inv_scales: obs_scales.iter().map(|s| R::of(1.0 / s)).collect(),
            taps: road_taps(&config),
            course: Arc::new(course),
        };
        let spec = EnvSpec {
            num_envs,
            obs_dim: obs_names.len(),
            act_dim: 2,
            obs_names,
            obs_scales,
            max_episode_steps: sim.episode_steps(),
            control_dt: sim.control_dt(),
            metric_names: METRIC_NAMES.iter().map(|s| s.to_string()).collect(),
        };
        let tiles = vec![Tile::new(hist_len); num_envs.div_ceil(LANES)];
        Ok(Self { config, spec, reference, d, tiles, pos: 0, is_reset: false })
    }

    fn state(&self, i: usize) -> [f64; 12] {
        let (t, l) = (&self.tiles[i / LANES], i % LANES);
        let mut s = [0.0; 12];
        for k in 0..10 {
            s[k] = t.x[k][l].wide();
        }
        s[10] = t.qf[l].wide();
        s[11] = t.qr[l].wide();
        s
    }

    fn accelerations(&self, i: usize) -> [f64; 3] {
        let (t, l) = (&self.tiles[i / LANES], i % LANES);
        [t.acc_b[l].wide(), t.acc_th[l].wide(), t.acc_p[l].wide()]
    }

    fn car_state(&self, i: usize) -> Result<CarState, EnvError> {
        if i >= self.num_cars() {
            return Err(EnvError::Other(format!(
                "car = {i} is out of range: 0 ..= {} (the batch's cars)",
                self.num_cars() - 1
            )));
        }
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        Ok(CarState {
            steps: self.tiles[i / LANES].steps[i % LANES] as u64,
            state: self.state(i),
            accelerations: self.accelerations(i),
        })
    }

    /// Number of cars whose observation is written (the rest of the last tile is padding).
    fn num_cars(&self) -> usize {
        self.spec.num_envs
    }

    fn reset_streams(
        &mut self,
        layout: ObsLayout,
        seed: u64,
        stream_of: &dyn Fn(usize) -> u64,
        obs: &mut [f32],
    ) -> Result<(), EnvError> {
        let n = self.num_cars();
        let od = self.spec.obs_dim;
        self.check_layout(layout, obs.len())?;
        self.pos = 0;
        let k = self.d.kernel;
        let mut block: ObsBlock = [[0.0; LANES]; 12];
        for (ti, t) in self.tiles.iter_mut().enumerate() {
            // the f32 sums' blocks start here (`Lanes::flush`)
            t.unflushed = 0;
            for l in 0..LANES {
                let car = ti * LANES + l;
                t.rng[l] = rng::stream_state(seed, stream_of(car));
                reset_lane(t, l, &k, &self.d.course, 0);
                t.clear_metrics(l);
            }
            let base = ti * LANES;
            let real = n.saturating_sub(base).min(LANES);
            let region = obs_region(layout, &mut obs[base * od..], real, od);
            write_obs(t, real, self.config.observation, &self.d, 0, layout, region, &mut block);
        }
        self.is_reset = true;
        Ok(())
    }
}

/// Starts a new episode in lane `l` of tile `t` (stream state already set).
fn reset_lane<R: Real>(t: &mut Tile<R>, l: usize, k: &Kernel<R>, c: &Course, pos: usize) {
    let (mut qf, mut qr) = (R::zero(), R::zero());
    if k.random {
        let hist: Vec<R> = if k.delayed && k.profile {
            // the rear wheel where the course puts it at the start
            let hist = rng_start(&k.road, k.hist_len, &mut t.rng[l]);
            let (lag, frac) = c.lag[0];
            let (n, frac) = (hist.len(), R::of(frac));
            (qf, qr) = (hist[n - 1], (R::one() - frac) * hist[n - 1 - lag] + frac * hist[n - 2 - lag]);
            hist
        } else {
            let mode = if k.delayed { RearRoad::Delayed } else { RearRoad::Independent };
            let (f, r, hist) = start(&k.road, mode, k.delay, k.lead, &mut t.rng[l]);
            (qf, qr) = (f, r);
            hist.into()
        };
        // the horizon (newest sample) goes to slot `pos`
        for (age, v) in hist.iter().rev().enumerate() {
            t.hist[(pos + k.hist_len - age) % k.hist_len][l] = *v;
        }
    }
    if k.det {
        qf += R::of(c.det_f[0]);
        qr += R::of(c.det_r[0]);
    }
    t.qf[l] = qf;
    t.qr[l] = qr;
    let x = static_equilibrium(qf, qr, &k.plant);
    for i in 0..10 {
        t.x[i][l] = x[i];
    }
    for i in 0..8 {
        t.wk[i][l] = R::zero();
    }
    t.acc_b[l] = R::zero();
    t.acc_th[l] = R::zero();
    t.acc_p[l] = R::zero();
    t.steps[l] = 0;
    t.pending[l] = false;
    t.mtvv_run[l] = R::zero();
}

/// The 9 `sensors` channels of lane `l`, SI.
#[inline(always)]
fn sensors<R: Real>(t: &Tile<R>, l: usize, p: &Plant<R>) -> [R; 9] {
    let x: [R; 10] = std::array::from_fn(|i| t.x[i][l]);
    crate::model::sensor_values(&x, [t.acc_b[l], t.acc_th[l], t.acc_p[l]], p)
}

/// Writes the observations of the first `real` lanes in `layout` (row-major: `real × obs_dim`;
/// lane blocks: the tile's `obs_dim × LANES`); the road horizon is in history slot `newest`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn write_obs<R: Real>(
    t: &Tile<R>,
    real: usize,
    preset: ObservationPreset,
    d: &Derived<R>,
    newest: usize,
    layout: ObsLayout,
    out: &mut [f32],
    block: &mut ObsBlock,
) {
    let (k, inv) = (&d.kernel, &d.inv_scales[..]);
    let p = &k.plant;
    let od = inv.len();
    assert!(real <= LANES && out.len() == obs_region_len(layout, real, od));
    assert!(layout == ObsLayout::Rows || preset.has_lane_blocks(), "lane blocks of {preset:?}");
    let x = &t.x;
    match preset {
        ObservationPreset::Paper => {
            // one channel: a row per car and a block of lanes are the same order
            for (l, o) in out[..real].iter_mut().enumerate() {
                *o = (t.acc_b[l] * inv[0]).narrow();
            }
        }
        ObservationPreset::Sensors => {
            let inv: &[R; 9] = inv.try_into().expect("9 sensor channels");
            let block: &mut [[f32; LANES]; 9] = (&mut block[..9]).try_into().unwrap();
            for l in 0..real {
                let v = sensors(t, l, p);
                for i in 0..9 {
                    block[i][l] = (v[i] * inv[i]).narrow();
                }
            }
            put_obs(layout, block, real, out);
        }
        ObservationPreset::Full => {
            let inv: &[R; 12] = inv.try_into().expect("12 state channels");
            for l in 0..real {
                for i in 0..10 {
                    block[i][l] = (x[i][l] * inv[i]).narrow();
                }
                block[10][l] = (t.qf[l] * inv[10]).narrow();
                block[11][l] = (t.qr[l] * inv[11]).narrow();
            }
            put_obs(layout, block, real, out);
        }
        ObservationPreset::Preview | ObservationPreset::PreviewState | ObservationPreset::FullPreview => {
            // the mechanical part first (the 9 sensors or the 10 states), then the road taps
            let head = if preset == ObservationPreset::Preview { 9 } else { 10 };
            for (l, row) in out.chunks_exact_mut(od).enumerate() {
                if head == 9 {
                    let v = sensors(t, l, p);
                    for i in 0..9 {
                        row[i] = (v[i] * inv[i]).narrow();
                    }
                } else {
                    for i in 0..10 {
                        row[i] = (x[i][l] * inv[i]).narrow();
                    }
                }
            }
            // the road taps, 32 at a time: interpolated lane by lane into a tap-major block
            // (contiguous, vectorised), then transposed into the rows. Writing the rows straight
            // from the history (a gather per value) cost as much as the physics.
            let hl = k.hist_len;
            const GROUP: usize = 32;
            let mut block = [[0f32; LANES]; GROUP];
            for (g, taps) in d.taps.chunks(GROUP).enumerate() {
                let base = head + g * GROUP;
                for ((tap, dst), s) in taps.iter().zip(block.iter_mut()).zip(&inv[base..]) {
                    let a = &t.hist[(newest + hl - tap.lag) % hl];
                    let b = &t.hist[(newest + 2 * hl - tap.lag - 1) % hl];
                    // the weights in f64, then rounded: in f64 the same operations as before
                    let s = s.wide();
                    let (wa, wb) = (R::of((1.0 - tap.frac) * s), R::of(tap.frac * s));
                    for l in 0..LANES {
                        dst[l] = (wa * a[l] + wb * b[l]).narrow();
                    }
                }
                let n = taps.len();
                for (l, row) in out.chunks_exact_mut(od).enumerate() {
                    for (o, src) in row[base..base + n].iter_mut().zip(&block[..n]) {
                        *o = src[l];
                    }
                }
            }
        }
    }
}

/// Where [`BatchEnv::step_in`] and [`BatchEnv::reset_streams_in`] write the observations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsLayout {
    /// Row-major, `n × obs_dim`: car `i`'s channel `c` at `i · obs_dim + c` ([`VecEnv`]'s layout).
    Rows,
    /// Channel-major per block of [`LANES`] cars, the kernel's own order: car `i`'s channel `c` at
    /// `(i / LANES · obs_dim + c) · LANES + i % LANES`, `ceil(n / LANES) · LANES · obs_dim` values
    /// (the last block's lanes past car n − 1 are left as they were). A policy that computes its
    /// networks lane-parallel reads a channel of consecutive cars as one run of values, instead
    /// of transposing the rows back (the trainer's forward pass: a quarter of a training run's
    /// CPU time was that copy, perf). For the `paper`, `sensors` and `full` observations.
    LaneBlocks,
}

/// Values of `n` cars' observations with `obs_dim` channels in `layout`.
pub fn obs_len(layout: ObsLayout, n: usize, obs_dim: usize) -> usize {
    match layout {
        ObsLayout::Rows => n * obs_dim,
        ObsLayout::LaneBlocks => n.div_ceil(LANES) * LANES * obs_dim,
    }
}

/// Length of one tile's observations of `real` lanes in `layout`.
fn obs_region_len(layout: ObsLayout, real: usize, od: usize) -> usize {
    match layout {
        ObsLayout::Rows => real * od,
        ObsLayout::LaneBlocks => LANES * od,
    }
}

/// A tile's observations: the start of `rest` (which begins at the tile's first value).
fn obs_region(layout: ObsLayout, rest: &mut [f32], real: usize, od: usize) -> &mut [f32] {
    &mut rest[..obs_region_len(layout, real, od)]
}

/// A tile's channel-major `block` into `out`, in `layout`, for the first `real` lanes.
#[inline(always)]
fn put_obs<const C: usize>(layout: ObsLayout, block: &[[f32; LANES]; C], real: usize, out: &mut [f32]) {
    match layout {
        ObsLayout::Rows => transpose_rows(block, real, out),
        ObsLayout::LaneBlocks => {
            for (dst, src) in out.chunks_exact_mut(LANES).zip(block) {
                dst[..real].copy_from_slice(&src[..real]);
            }
        }
    }
}

/// The row-major observations `out[l·C + i] = block[i][l]` of the first `real` lanes, from a
/// channel-major block (which the lane loops fill with vector stores). Eight rows at a time are one
/// contiguous run of 8·C values that LLVM writes with vector moves; writing the rows straight
/// from the lane loop made it emit AVX-512 scatters, 14 % of a `sensors` step at N = 256 (perf).
///
/// When AVX2 is enabled at compile time (the workspace's `target-cpu=native` on such a CPU) the
/// first 8 channels of 8 rows are one 8×8 register transpose (8 loads, 24 shuffles, 8 stores):
/// LLVM's own code for the plain loop took 17 instructions per `sensors` row (callgrind, 6 % of a
/// step on an AVX2 EPYC), the transpose and the 9th channel about 7. Both copy the same values.
#[inline(always)]
fn transpose_rows<const C: usize>(block: &[[f32; LANES]; C], real: usize, out: &mut [f32]) {
    debug_assert_eq!(out.len(), real * C);
    let mut groups = out.chunks_exact_mut(8 * C);
    for (g, dst) in (&mut groups).enumerate() {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        let first = if C >= 8 {
            transpose8x8(block, 8 * g, dst);
            8
        } else {
            0
        };
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        let first = 0;
        for r in 0..8 {
            for i in first..C {
                dst[C * r + i] = block[i][8 * g + r];
            }
        }
    }
    let done = real / 8 * 8;
    for (r, row) in groups.into_remainder().chunks_exact_mut(C).enumerate() {
        for i in 0..C {
            row[i] = block[i][done + r];
        }
    }
}

/// `dst[C·r + i] = block[i][lane + r]` for the channels `i < 8` and rows `r < 8`.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
fn transpose8x8<const C: usize>(block: &[[f32; LANES]; C], lane: usize, dst: &mut [f32]) {
    use std::arch::x86_64::*;
    assert!(C >= 8 && lane + 8 <= LANES && dst.len() >= 7 * C + 8);
    // SAFETY: AVX2 is enabled at compile time; every load reads block[i][lane..lane + 8] and
    // every store writes dst[C·r..C·r + 8], in bounds by the assertion.
    unsafe {
        let v: [__m256; 8] = std::array::from_fn(|i| _mm256_loadu_ps(block[i].as_ptr().add(lane)));
        // pairs of channels interleaved, then quadruples, then the 128-bit halves swapped
        let lo = |a, b| _mm256_unpacklo_ps(a, b);
        let hi = |a, b| _mm256_unpackhi_ps(a, b);
        let t = [lo(v[0], v[1]), hi(v[0], v[1]), lo(v[2], v[3]), hi(v[2], v[3])];
        let u = [lo(v[4], v[5]), hi(v[4], v[5]), lo(v[6], v[7]), hi(v[6], v[7])];
        let s = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xee>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xee>(t[1], t[3]),
        ];
        let w = [
            _mm256_shuffle_ps::<0x44>(u[0], u[2]),
            _mm256_shuffle_ps::<0xee>(u[0], u[2]),
            _mm256_shuffle_ps::<0x44>(u[1], u[3]),
            _mm256_shuffle_ps::<0xee>(u[1], u[3]),
        ];
        for r in 0..4 {
            _mm256_storeu_ps(dst.as_mut_ptr().add(C * r), _mm256_permute2f128_ps::<0x20>(s[r], w[r]));
            _mm256_storeu_ps(dst.as_mut_ptr().add(C * (r + 4)), _mm256_permute2f128_ps::<0x31>(s[r], w[r]));
        }
    }
}

/// Everything one chunk of cars needs for a step.
struct ChunkOut<'a> {
    actions: &'a [f32],
    /// In `layout`.
    obs: &'a mut [f32],
    layout: ObsLayout,
    rewards: &'a mut [f32],
    terminated: &'a mut [u8],
    truncated: &'a mut [u8],
}

/// What the batch keeps per precision beyond the arithmetic: this thread's [`Scratch`] block
/// (reused by every step: zeroing a fresh one per call cost ~50 ns, a sixth of a one-car step; a
/// trait because a `thread_local!` cannot be generic) and where the metric sums live. In f64 the
/// tile's sums are the totals; in f32 they are a block of at most [`FLUSH`] physics steps that
/// `flush` adds to f64 totals, so that the lane loop runs in f32 alone (f64 sums in it kept LLVM
/// from vectorising it: 7 M car-steps/s on one thread against 38 M without them).
trait Lanes: Real {
    fn with_scratch<T>(f: impl FnOnce(&mut Scratch<Self>) -> T) -> T;
    /// The tile sums in blocks flushed to f64 totals.
    fn blocked() -> bool;
    /// Called after every physics step of a tile: adds a full block to the totals. The blocks
    /// start at the tile's reset and end every `FLUSH` steps whatever else is called (reading the
    /// metrics does not flush), so that the sums' rounding depends on the seed and the actions
    /// alone.
    fn flush(t: &mut Tile<Self>);
    /// The tile's sums over each lane's episode so far, in f64: the totals plus the open block.
    fn totals(t: &Tile<Self>) -> std::borrow::Cow<'_, Sums<f64>>;
}

/// A thread-local `Scratch` block of precision `$t`.
macro_rules! with_scratch {
    ($t:ty, $f:expr) => {{
        const HELD: Held<$t> = Held {
            u_f: [0.0; LANES],
            u_r: [0.0; LANES],
            cef: [0.0; LANES],
            ccf: [0.0; LANES],
            cer: [0.0; LANES],
            ccr: [0.0; LANES],
            ang_f: [0.0; LANES],
            ang_r: [0.0; LANES],
            live: [0.0; LANES],
        };
        thread_local! {
            static SCRATCH: RefCell<Scratch<$t>> = const {
                RefCell::new(Scratch { held: [HELD; TILES_PER_CHUNK], obs: [[0.0; LANES]; 12] })
            };
        }
        SCRATCH.with(|u| $f(&mut u.borrow_mut()))
    }};
}

impl Lanes for f64 {
    fn with_scratch<T>(f: impl FnOnce(&mut Scratch<Self>) -> T) -> T {
        with_scratch!(f64, f)
    }
    fn blocked() -> bool {
        false
    }
    #[inline(always)]
    fn flush(_: &mut Tile<Self>) {}
    fn totals(t: &Tile<Self>) -> std::borrow::Cow<'_, Sums<f64>> {
        std::borrow::Cow::Borrowed(&t.sums)
    }
}

impl Lanes for f32 {
    fn with_scratch<T>(f: impl FnOnce(&mut Scratch<Self>) -> T) -> T {
        with_scratch!(f32, f)
    }
    fn blocked() -> bool {
        true
    }
    #[inline(always)]
    fn flush(t: &mut Tile<Self>) {
        t.unflushed += 1;
        if t.unflushed >= FLUSH {
            let totals = t.totals.as_mut().expect("an f32 tile has totals");
            for (tot, part) in totals.arrays_mut().zip(t.sums.arrays_mut()) {
                for l in 0..LANES {
                    tot[l] += part[l] as f64;
                    part[l] = 0.0;
                }
            }
            t.unflushed = 0;
        }
    }
    fn totals(t: &Tile<Self>) -> std::borrow::Cow<'_, Sums<f64>> {
        let mut sums = t.totals.as_deref().expect("an f32 tile has totals").clone();
        let mut open = t.sums.clone();
        for (tot, part) in sums.arrays_mut().zip(open.arrays_mut()) {
            for l in 0..LANES {
                tot[l] += part[l] as f64;
            }
        }
        std::borrow::Cow::Owned(sums)
    }
}

impl<R: Lanes> Batch<R> {
    fn step_chunk(tiles: &mut [Tile<R>], out: ChunkOut<'_>, d: &Derived<R>, cfg: &Config, od: usize, pos: usize) {
        R::with_scratch(|u| Self::step_chunk_with(tiles, out, d, cfg, od, pos, u))
    }

    /// A chunk's step: every tile's inputs, one [`advance_tiles`] call for the physics of all of
    /// them, then every tile's flags, rewards, autoresets and observations. A partial tile computes
    /// its real lanes only (rounding N = 1 up to 8 lanes made its step 305-313 ns against 221-233
    /// ns, criterion `step/default/1`); a full one runs with the lane count a constant, which LLVM
    /// vectorises without remainder loops.
    fn step_chunk_with(
        tiles: &mut [Tile<R>],
        mut out: ChunkOut<'_>,
        d: &Derived<R>,
        cfg: &Config,
        od: usize,
        pos: usize,
        u: &mut Scratch<R>,
    ) {
        assert!(tiles.len() <= TILES_PER_CHUNK);
        let cars = out.rewards.len();
        let real = |ti: usize| cars.saturating_sub(ti * LANES).min(LANES);
        for ((ti, t), held) in tiles.iter().enumerate().zip(&mut u.held) {
            if real(ti) == LANES {
                Self::hold_inputs(t, ti * LANES, LANES, &out, d, cfg, held);
            } else {
                Self::hold_inputs(t, ti * LANES, real(ti), &out, d, cfg, held);
            }
        }
        let mut cost = [zeros::<R>(); TILES_PER_CHUNK];
        advance_tiles(tiles, &u.held, &d.kernel, &d.course, pos, cars, &mut cost);
        for ((ti, t), cost) in tiles.iter_mut().enumerate().zip(&cost) {
            if real(ti) == LANES {
                Self::finish_tile(t, ti * LANES, LANES, cost, &mut out, d, cfg, od, pos, &mut u.obs);
            } else {
                Self::finish_tile(t, ti * LANES, real(ti), cost, &mut out, d, cfg, od, pos, &mut u.obs);
            }
        }
    }

    /// A tile's inputs for the step, from the actions of its `real` cars (cars `base..base + real`
    /// of the chunk) and the control mode.
    #[inline(always)]
    fn hold_inputs(
        t: &Tile<R>,
        base: usize,
        real: usize,
        out: &ChunkOut<'_>,
        d: &Derived<R>,
        cfg: &Config,
        u: &mut Held<R>,
    ) {
        // actions, clipped and zero-padded to the tile
        let mut af = zeros::<R>();
        let mut ar = zeros::<R>();
        let one = R::one();
        for (l, a) in out.actions[base * 2..(base + real) * 2].chunks_exact(2).enumerate() {
            // max then min is `clamp` for the finite actions `step` admits
            af[l] = R::of_f32(a[0]).max(-one).min(one);
            ar[l] = R::of_f32(a[1]).max(-one).min(one);
        }
        // branch-free so that it vectorises (the `if` form took 6 instructions per car)
        for l in 0..real {
            u.live[l] = R::of(!t.pending[l] as u8 as f64);
        }
        let (pe, pc) = d.passive_c;
        match cfg.control.mode {
            ControlMode::Active | ControlMode::Passive => {
                let fmax = R::of(if cfg.control.mode == ControlMode::Active { cfg.control.max_force } else { 0.0 });
                for l in 0..real {
                    u.u_f[l] = af[l] * fmax;
                    u.u_r[l] = ar[l] * fmax;
                    u.cef[l] = pe;
                    u.ccf[l] = pc;
                    u.cer[l] = pe;
                    u.ccr[l] = pc;
                    u.ang_f[l] = d.passive_angle;
                    u.ang_r[l] = d.passive_angle;
                }
            }
            ControlMode::SemiActive => {
                // the damper map in f64, its coefficients rounded (in f64 the same operations)
                for l in 0..real {
                    let (cf, cr) = (d.semi.average(af[l].wide()), d.semi.average(ar[l].wide()));
                    u.u_f[l] = R::zero();
                    u.u_r[l] = R::zero();
                    u.cef[l] = R::of(cf * d.semi.ext_ratio);
                    u.ccf[l] = R::of(cf * d.semi.comp_ratio);
                    u.cer[l] = R::of(cr * d.semi.ext_ratio);
                    u.ccr[l] = R::of(cr * d.semi.comp_ratio);
                    u.ang_f[l] = R::of(stepper_angle_deg(cf));
                    u.ang_r[l] = R::of(stepper_angle_deg(cr));
                }
            }
        }
    }

    /// A tile's flags, rewards (from its mean `cost` per lane), autoresets and observations after
    /// its physics step.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn finish_tile(
        t: &mut Tile<R>,
        base: usize,
        real: usize,
        cost: &L<R>,
        out: &mut ChunkOut<'_>,
        d: &Derived<R>,
        cfg: &Config,
        od: usize,
        pos: usize,
        obs: &mut ObsBlock,
    ) {
        let k = &d.kernel;
        let end_pos = (pos + k.substeps) % k.hist_len;
        // any lane that ends its episode or waits for its autoreset: an OR over the tile, which
        // vectorises; the flags themselves only when one does
        let mut flagged = false;
        for l in 0..real {
            let (te, tr) = episode_flags(t, l, k);
            flagged |= te | tr | t.pending[l];
        }
        let rewards = &mut out.rewards[base..base + real];
        let terminated = &mut out.terminated[base..base + real];
        let truncated = &mut out.truncated[base..base + real];
        if !flagged {
            // most steps end no episode and start none: no per-lane branches then (the flag
            // arrays, reward masks and per-lane loops cost 3 % of a 1024-car f32 step)
            for (r, c) in rewards.iter_mut().zip(cost) {
                *r = (-*c).narrow();
            }
            terminated.fill(0);
            truncated.fill(0);
        } else {
            Self::end_episodes(t, real, cost, rewards, terminated, truncated, k, &d.course, end_pos);
        }
        let region = obs_region(out.layout, &mut out.obs[base * od..], real, od);
        write_obs(t, real, cfg.observation, d, end_pos, out.layout, region, obs);
    }

    /// The flags and rewards of a tile some of whose lanes end their episode or start a new one,
    /// and those lanes' autoresets.
    #[allow(clippy::too_many_arguments)]
    #[cold]
    fn end_episodes(
        t: &mut Tile<R>,
        real: usize,
        cost: &L<R>,
        rewards: &mut [f32],
        terminated: &mut [u8],
        truncated: &mut [u8],
        k: &Kernel<R>,
        course: &Course,
        end_pos: usize,
    ) {
        let mut term = [false; LANES];
        let mut trunc = [false; LANES];
        for l in 0..real {
            (term[l], trunc[l]) = episode_flags(t, l, k);
        }
        for l in 0..real {
            let live = !t.pending[l];
            rewards[l] = if live { (-cost[l]).narrow() } else { 0.0 };
            terminated[l] = (live & term[l]) as u8;
            truncated[l] = (live & trunc[l]) as u8;
        }
        for l in 0..real {
            if t.pending[l] {
                // NEXT_STEP autoreset: this call starts the new episode. The look-ahead's
                // last `lead` samples were drawn but never driven: the new episode starts
                // where the stream of a car without look-ahead would be, so that every
                // episode's road is the same for every `road.preview`.
                rng::rewind_pairs(&mut t.rng[l], k.lead as u64);
                reset_lane(t, l, k, course, end_pos);
            } else if term[l] | trunc[l] {
                t.pending[l] = true;
                if term[l] {
                    // a diverged car pays for the rest of its episode: the control periods
                    // left after this one, plus this one (here, off the vectorised path)
                    let left = (k.episode_phys.saturating_sub(t.steps[l]) as f64 / k.substeps as f64).round() + 1.0;
                    rewards[l] = (-DIVERGED_COST * left) as f32;
                }
            }
        }
    }
}

/// Lane `l`'s (terminated, truncated) after its physics step: a non-finite state or a displacement
/// beyond the limit, measured from where the car would rest on the road under it (a measured road
/// or a kerb may lift the whole car; on the random road this is within millimetres of the
/// displacement itself); else the episode's last physics step. Branch-free, so that the loops
/// over a tile vectorise.
#[inline(always)]
fn episode_flags<R: Real>(t: &Tile<R>, l: usize, k: &Kernel<R>) -> (bool, bool) {
    let (wa, wb) = (k.plant.a / (k.plant.a + k.plant.b), k.plant.b / (k.plant.a + k.plant.b));
    let limit = R::of(DIVERGENCE_LIMIT);
    let x = &t.x;
    let rest = wb * t.qf[l] + wa * t.qr[l];
    let within = ((x[0][l] - rest).abs() <= limit)
        & ((x[1][l] - rest).abs() <= limit)
        & ((x[3][l] - t.qf[l]).abs() <= limit)
        & ((x[4][l] - t.qr[l]).abs() <= limit);
    let finite = x[2][l].is_finite()
        & x[5][l].is_finite()
        & x[6][l].is_finite()
        & x[7][l].is_finite()
        & x[8][l].is_finite()
        & x[9][l].is_finite();
    (!(within & finite), within & finite & (t.steps[l] >= k.episode_phys))
}

impl VecEnv for BatchEnv {
    fn spec(&self) -> &EnvSpec {
        with_batch!(&self.inner, b => &b.spec)
    }

    /// Car `i` drives stream `seed + i`, or `seed + (i mod road.streams)` when that is set.
    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        with_batch!(&mut self.inner, b => b.reset(seed, obs))
    }

    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<(), EnvError> {
        with_batch!(&mut self.inner, b => b.step(ObsLayout::Rows, actions, out))
    }

    fn metrics(&mut self) -> Result<Metrics, EnvError> {
        with_batch!(&mut self.inner, b => b.metrics())
    }

    fn car_state(&mut self, car: usize) -> Result<CarState, EnvError> {
        with_batch!(&self.inner, b => b.car_state(car))
    }

    fn config_json(&self) -> Option<serde_json::Value> {
        serde_json::from_str(&self.config().to_json()).ok()
    }
}

impl<R: Lanes> Batch<R> {
    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        match self.config.road.streams {
            0 => self.reset_streams(ObsLayout::Rows, seed, &|car| car as u64, obs),
            k => self.reset_streams(ObsLayout::Rows, seed, &|car| car as u64 % k, obs),
        }
    }

    /// Checks that the preset has `layout` and that `got` observation values are its length.
    fn check_layout(&self, layout: ObsLayout, got: usize) -> Result<(), EnvError> {
        self.check_has_layout(layout)?;
        let expected = obs_len(layout, self.num_cars(), self.spec.obs_dim);
        if got != expected {
            return Err(EnvError::WrongLength { what: "obs", expected, got });
        }
        Ok(())
    }

    /// Checks that the preset has `layout`.
    fn check_has_layout(&self, layout: ObsLayout) -> Result<(), EnvError> {
        if layout == ObsLayout::LaneBlocks && !self.config.observation.has_lane_blocks() {
            return Err(EnvError::Config(format!(
                "observation = {:?} has no lane-block layout (paper, sensors and full have one)",
                self.config.observation
            )));
        }
        Ok(())
    }

    fn step(&mut self, layout: ObsLayout, actions: &[f32], out: StepBuffers<'_>) -> Result<(), EnvError> {
        self.check_has_layout(layout)?;
        check_step_buffers_with(&self.spec, obs_len(layout, self.num_cars(), self.spec.obs_dim), actions, &out)?;
        check_actions_finite(actions, self.spec.act_dim)?;
        if !self.is_reset {
            return Err(EnvError::NotReset);
        }
        let od = self.spec.obs_dim;
        let (d, cfg, pos) = (&self.d, &self.config, self.pos);
        let n = self.spec.num_envs;
        if n <= CHUNK_CARS {
            let chunk = ChunkOut {
                actions,
                obs: out.obs,
                layout,
                rewards: out.rewards,
                terminated: out.terminated,
                truncated: out.truncated,
            };
            Self::step_chunk(&mut self.tiles, chunk, d, cfg, od, pos);
        } else {
            let work: Vec<(&mut [Tile<R>], ChunkOut<'_>)> = self
                .tiles
                .chunks_mut(TILES_PER_CHUNK)
                .zip(actions.chunks(CHUNK_CARS * 2))
                .zip(out.obs.chunks_mut(CHUNK_CARS * od))
                .zip(out.rewards.chunks_mut(CHUNK_CARS))
                .zip(out.terminated.chunks_mut(CHUNK_CARS))
                .zip(out.truncated.chunks_mut(CHUNK_CARS))
                .map(|(((((tiles, actions), obs), rewards), terminated), truncated)| {
                    (tiles, ChunkOut { actions, obs, layout, rewards, terminated, truncated })
                })
                .collect();
            if rayon::current_thread_index().is_none() {
                // called from outside any rayon pool: the env's own team (see `team`), which
                // spares the two thread wake-ups per call that handing the step to rayon costs
                let work: Vec<Mutex<Option<_>>> = work.into_iter().map(|w| Mutex::new(Some(w))).collect();
                Team::global().run(work.len(), &|i| {
                    let w = work[i].lock().unwrap_or_else(|e| e.into_inner()).take();
                    if let Some((tiles, chunk)) = w {
                        Self::step_chunk(tiles, chunk, d, cfg, od, pos);
                    }
                });
            } else {
                work.into_par_iter().for_each(|(tiles, chunk)| Self::step_chunk(tiles, chunk, d, cfg, od, pos));
            }
        }
        self.pos = (self.pos + self.d.kernel.substeps) % self.d.kernel.hist_len;
        Ok(())
    }

    fn metrics(&mut self) -> Result<Metrics, EnvError> {
        if !self.d.kernel.metrics {
            return Err(EnvError::MetricsOff);
        }
        let n = self.num_cars();
        // the static loads the kernel caps the tyre forces at (an airborne wheel: ratio 0 exactly)
        let (static_f, static_r) = (self.d.kernel.static_f.wide(), self.d.kernel.static_r.wide());
        let names: Vec<String> = METRIC_NAMES.iter().map(|s| s.to_string()).collect();
        let mut values = Vec::with_capacity(n * names.len());
        let totals: Vec<_> = self.tiles.iter().map(R::totals).collect();
        for car in 0..n {
            let (t, l) = (&self.tiles[car / LANES], car % LANES);
            let sums = &totals[car / LANES];
            let s = sums.samples[l];
            let inv = if s > 0.0 { 1.0 / s } else { f64::NAN };
            // extremes and doses of no sample are NaN, as every mean is
            let measured = |v: f64| if s > 0.0 { v } else { f64::NAN };
            let rms = |i: usize| {
                let m = sums.sum[i][l] * inv;
                (sums.sumsq[i][l] * inv - m * m).max(0.0).sqrt()
            };
            let row = [
                rms(0),
                rms(1),
                rms(2),
                rms(3),
                rms(4),
                rms(5),
                rms(6),
                (sums.aw_sq[l] * inv).sqrt(),
                sums.liftoff[l] * inv,
                sums.j_sum[l] * inv,
                t.peak[l].wide(),
                (sums.fsq_f[l] * inv).sqrt(),
                (sums.fsq_r[l] * inv).sqrt(),
                sums.sum[3][l] * inv,
                sums.sum[4][l] * inv,
                sums.ang_sum_f[l] * inv,
                sums.ang_sum_r[l] * inv,
                measured(t.acc_peak[0][l].wide()),
                measured(t.acc_peak[1][l].wide()),
                measured(t.acc_peak[2][l].wide()),
                measured(t.travel_max[0][l].wide()),
                measured(t.travel_max[1][l].wide()),
                measured(1.0 - t.tyre_max[0][l].wide() / static_f),
                measured(1.0 - t.tyre_max[1][l].wide() / static_r),
                measured((sums.vdv4[l] * self.config.sim.dt).sqrt().sqrt()),
                measured(t.mtvv_max[l].wide().sqrt()),
                sums.stops[l] * inv,
                s,
            ];
            values.extend_from_slice(&row);
        }
        Ok(Metrics { names, num_envs: n, values })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_transpose<const C: usize>() {
        let mut block = [[0f32; LANES]; C];
        for (i, ch) in block.iter_mut().enumerate() {
            for (l, v) in ch.iter_mut().enumerate() {
                *v = (1000 * i + l) as f32;
            }
        }
        for real in [0, 1, 7, 8, 13, 63, 64] {
            let mut out = vec![-1f32; real * C];
            transpose_rows(&block, real, &mut out);
            for l in 0..real {
                for i in 0..C {
                    assert_eq!(out[l * C + i], block[i][l], "C = {C}, {real} rows: row {l}, channel {i}");
                }
            }
        }
    }

    #[test]
    fn observation_rows_are_the_block_transposed() {
        check_transpose::<9>();
        check_transpose::<12>();
    }
}
