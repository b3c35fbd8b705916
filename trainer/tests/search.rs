//! The search strategies on known functions (a shifted, rotated ellipsoid and a shifted
//! Rosenbrock) to a stated precision within a stated number of evaluations, and their
//! determinism through the ask/tell interface and a checkpoint (serialise, restore) mid-run.
//!
//! Every function is minimised: the strategies maximise fitness, so they are told `−f`.
//! "Evaluations" counts every individual asked; the precision is the best `f` seen. The
//! budgets are about 1.5–2 × what the implementation needs here (seeds 1–3 all pass), so that
//! a regression (a wrong constant slowing adaptation several-fold) fails while the seeds'
//! spread does not.

use halfcar_trainer::ga::Rng;
use halfcar_trainer::search::{CmaEs, CmaesConfig, Covariance, Pgpe, PgpeConfig, Search, Snes, SnesConfig, Strategy};

/// A test function: `f(x) ≥ 0` with its minimum 0 at a shifted point.
struct Problem {
    shift: Vec<f64>,
    rot: Vec<Vec<f64>>,
    kind: Kind,
}

#[derive(Clone, Copy)]
enum Kind {
    /// `Σ cond^{i/(n−1)} y_i²`, `y = R (x − x*)`.
    Ellipsoid(f64),
    /// `Σ 100 (z_i² − z_{i+1})² + (1 − z_i)²`, `z = x − x* + 1`.
    Rosenbrock,
}

impl Problem {
    fn new(n: usize, kind: Kind, rotate: bool, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let shift: Vec<f64> = (0..n).map(|_| 2.0 * rng.uniform() - 1.0).collect();
        // a random rotation: Gram–Schmidt of a Gaussian matrix (Haar-distributed)
        let mut rot: Vec<Vec<f64>> = Vec::new();
        for i in 0..n {
            let mut v: Vec<f64> = if rotate {
                (0..n).map(|_| rng.normal()).collect()
            } else {
                (0..n).map(|j| (i == j) as u8 as f64).collect()
            };
            for u in &rot {
                let d: f64 = v.iter().zip(u).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(a, b)| *a -= d * b);
            }
            let nv = v.iter().map(|a| a * a).sum::<f64>().sqrt();
            v.iter_mut().for_each(|a| *a /= nv);
            rot.push(v);
        }
        Self { shift, rot, kind }
    }

    fn f(&self, x: &[f64]) -> f64 {
        let n = x.len();
        let d: Vec<f64> = x.iter().zip(&self.shift).map(|(a, b)| a - b).collect();
        match self.kind {
            Kind::Ellipsoid(cond) => (0..n)
                .map(|i| {
                    let y: f64 = self.rot[i].iter().zip(&d).map(|(r, v)| r * v).sum();
                    cond.powf(i as f64 / (n - 1) as f64) * y * y
                })
                .sum(),
            Kind::Rosenbrock => {
                let z: Vec<f64> = d.iter().map(|v| v + 1.0).collect();
                z.windows(2).map(|w| 100.0 * (w[0] * w[0] - w[1]).powi(2) + (1.0 - w[0]).powi(2)).sum()
            }
        }
    }
}

/// Runs `s` on `p` until the best `f` is below `target` or `budget` evaluations are spent;
/// returns (evaluations used, best f).
fn solve(s: &mut dyn Search, p: &Problem, target: f64, budget: usize) -> (usize, f64) {
    let mut evals = 0;
    let mut best = f64::INFINITY;
    while evals < budget {
        let xs = s.ask();
        let fs: Vec<f64> = xs.iter().map(|x| p.f(x)).collect();
        evals += xs.len();
        best = fs.iter().copied().fold(best, f64::min);
        if best < target {
            break;
        }
        s.tell(&fs.iter().map(|f| -f).collect::<Vec<_>>());
    }
    (evals, best)
}

/// The literature's default population 4 + ⌊3 ln n⌋ (CMA-ES and SNES).
fn default_lambda(n: usize) -> usize {
    4 + (3.0 * (n as f64).ln()).floor() as usize
}

fn check(
    name: &str,
    mk: &dyn Fn(u64) -> Box<dyn Search>,
    n: usize,
    kind: Kind,
    rotate: bool,
    target: f64,
    budget: usize,
) {
    for seed in 1..=3 {
        let p = Problem::new(n, kind, rotate, 100 + seed);
        let (evals, best) = solve(mk(seed).as_mut(), &p, target, budget);
        eprintln!("{name} seed {seed}: {evals} evaluations, best f {best:.3e}");
        assert!(best < target, "{name} seed {seed}: best f {best:.3e} after {evals} evaluations (target {target:e})");
    }
}

/// As [`check`] on seeds `1..=seeds`, for a function with a local minimum that a small population
/// can stop at: at least `solved` of the seeds must reach `target` within `budget` evaluations.
#[allow(clippy::too_many_arguments)]
fn check_rate(
    name: &str,
    mk: &dyn Fn(u64) -> Box<dyn Search>,
    n: usize,
    kind: Kind,
    target: f64,
    budget: usize,
    seeds: u64,
    solved: usize,
) {
    let mut ok = 0;
    for seed in 1..=seeds {
        let p = Problem::new(n, kind, false, 100 + seed);
        let (evals, best) = solve(mk(seed).as_mut(), &p, target, budget);
        eprintln!("{name} seed {seed}: {evals} evaluations, best f {best:.3e}");
        ok += usize::from(best < target);
    }
    assert!(ok >= solved, "{name}: {ok} of {seeds} seeds reached f < {target:e} in {budget} evaluations, not {solved}");
}

fn cmaes(n: usize, sigma0: f64, covariance: Covariance) -> impl Fn(u64) -> Box<dyn Search> {
    move |seed| {
        let cfg = CmaesConfig { sigma0, covariance, eigen_interval: 0, ..CmaesConfig::default() };
        Box::new(CmaEs::new(cfg, vec![0.0; n], default_lambda(n), seed))
    }
}

fn snes(n: usize, sigma0: f64, lambda: usize) -> impl Fn(u64) -> Box<dyn Search> {
    move |seed| Box::new(Snes::new(SnesConfig { sigma0, ..SnesConfig::default() }, vec![0.0; n], lambda, seed))
}

fn pgpe(n: usize, cfg: PgpeConfig, lambda: usize) -> impl Fn(u64) -> Box<dyn Search> {
    move |seed| Box::new(Pgpe::new(cfg.clone(), vec![0.0; n], lambda, seed))
}

/// CMA-ES, full covariance, default λ (10 at n = 10, 14 at n = 30), σ₀ = 0.5 from the origin,
/// the tutorial's lazy decomposition (`eigen_interval = 0`).
/// Measured here (seeds 1–3): 5.4–6.0 × 10³ evaluations for the 10-D ellipsoid of condition
/// 10⁶ to f < 10⁻⁸, 2.9–7.2 × 10³ for the 10-D Rosenbrock, 3.8–3.9 × 10⁴ for the 30-D ellipsoid:
/// the order Hansen reports for the default CMA-ES (about 6 × 10³ evaluations at n = 10 on
/// both; Hansen & Ostermeier, Evolutionary Computation 9(2), 2001; the tutorial's "learning
/// the covariance takes about n² evaluations"-scaling, 10× more for 30-D). Rosenbrock has a
/// local minimum near f ≈ 4 (n ≥ 4) where a default-λ run can stop, a known property of small
/// populations on that function: 2 of 20 seeds here (seeds 1 and 4), so the test asks 16 of 20
/// seeds (80 %) to reach 10⁻⁸ within 13 000 evaluations (a run that stops there uses them up).
#[test]
fn cmaes_solves_the_rotated_ellipsoid_and_rosenbrock() {
    let full = |n| cmaes(n, 0.5, Covariance::Full);
    check("CMA-ES 10-D ellipsoid", &full(10), 10, Kind::Ellipsoid(1e6), true, 1e-8, 12_000);
    check_rate("CMA-ES 10-D Rosenbrock", &full(10), 10, Kind::Rosenbrock, 1e-8, 13_000, 20, 16);
    check("CMA-ES 30-D ellipsoid", &full(30), 30, Kind::Ellipsoid(1e6), true, 1e-8, 60_000);
}

/// sep-CMA-ES (diagonal covariance) learns scales, not rotations (Ros & Hansen 2008): on the
/// axis-parallel 30-D ellipsoid of condition 10⁶ it needs 7.5–8.3 × 10³ evaluations here (linear
/// in n, the point of the separable form; the full form needs 3.9 × 10⁴ on the rotated one), on
/// the rotated 30-D ellipsoid of a fair condition 10² 1.4–1.7 × 10⁴, on the 10-D Rosenbrock
/// (whose valley is not axis-parallel) 8.2–8.5 × 10⁴, about 14× the full form.
#[test]
fn separable_cmaes_solves_scaled_problems_and_slowly_rosenbrock() {
    let sep = |n| cmaes(n, 0.5, Covariance::Separable);
    check("sep-CMA-ES 30-D axis-parallel ellipsoid", &sep(30), 30, Kind::Ellipsoid(1e6), false, 1e-8, 16_000);
    check("sep-CMA-ES 30-D rotated ellipsoid (cond 1e2)", &sep(30), 30, Kind::Ellipsoid(1e2), true, 1e-8, 30_000);
    check("sep-CMA-ES 10-D Rosenbrock", &sep(10), 10, Kind::Rosenbrock, false, 1e-8, 160_000);
    // Covariance::Auto picks the separable form above full_max_genes
    let auto = CmaEs::new(CmaesConfig { full_max_genes: 20, ..CmaesConfig::default() }, vec![0.0; 30], 14, 1);
    assert!(auto.separable && auto.b.is_empty());
    assert!(!CmaEs::new(CmaesConfig::default(), vec![0.0; 30], 14, 1).separable);
}

/// SNES is separable too (Schaul et al. 2011 use it for high dimensions, not for correlated
/// problems): on a rotated ellipsoid of condition 10⁶ it does not reach 10⁻⁸ in 10⁶ evaluations
/// at n = 10 (best 5–38 here), so the fair targets are the rotated ellipsoid of condition 10²
/// (10-D: 0.9–1.4 × 10⁴ evaluations to 10⁻⁸; 50-D: 4.2–11 × 10⁴) and the 10-D Rosenbrock to
/// f < 0.1 (0.2–4.2 × 10⁵: the curved valley is slow for a diagonal Gaussian).
#[test]
fn snes_solves_the_moderately_conditioned_rotated_ellipsoid_and_reaches_rosenbrocks_valley() {
    let mk = |n| snes(n, 0.5, default_lambda(n));
    check("SNES 10-D rotated ellipsoid (cond 1e2)", &mk(10), 10, Kind::Ellipsoid(1e2), true, 1e-8, 40_000);
    check("SNES 50-D rotated ellipsoid (cond 1e2)", &mk(50), 50, Kind::Ellipsoid(1e2), true, 1e-8, 240_000);
    check("SNES 10-D Rosenbrock", &mk(10), 10, Kind::Rosenbrock, false, 0.1, 1_100_000);
}

/// PGPE with ClipUp moves its centre by at most v_max per generation (here σ₀ √n / 18 = 0.088 at
/// n = 10, 0.15 at n = 30) with momentum 0.9: it is built for noisy policy search, and its
/// precision on a smooth function is bounded by that speed (the centre circles the optimum at
/// about the step size α = v_max/2: f stalls near 0.02 on the 10-D ellipsoid of condition
/// 10², 0.5 at 30-D). Fair targets: the 10-D rotated ellipsoid (cond 10², f(0) ≈ 150) to 0.1
/// (5.0–7.4 × 10³ evaluations here, λ = 20), the 30-D one to 1 (2.2–4.4 × 10⁴, λ = 40), the
/// 10-D Rosenbrock (f(0) ≈ 10³) to 1 (1.3–2.0 × 10⁴).
#[test]
fn pgpe_descends_the_rotated_ellipsoid_and_rosenbrock_to_its_speeds_precision() {
    let c = PgpeConfig { sigma0: 0.5, ..PgpeConfig::default() };
    check(
        "PGPE 10-D rotated ellipsoid (cond 1e2)",
        &pgpe(10, c.clone(), 20),
        10,
        Kind::Ellipsoid(1e2),
        true,
        0.1,
        14_000,
    );
    check(
        "PGPE 30-D rotated ellipsoid (cond 1e2)",
        &pgpe(30, c.clone(), 40),
        30,
        Kind::Ellipsoid(1e2),
        true,
        1.0,
        72_000,
    );
    check("PGPE 10-D Rosenbrock", &pgpe(10, c.clone(), 20), 10, Kind::Rosenbrock, false, 1.0, 250_000);
}

/// The strategies of the trainer (λ = 12, 40 genes), each run for 30 generations: twice from
/// the seed, and once serialised (bincode, as the checkpoint) and restored after 11
/// generations. All three give the same individuals to the bit.
#[test]
fn every_strategy_is_deterministic_and_continues_bit_for_bit_from_its_serialised_state() {
    use halfcar_trainer::ga::GaConfig;
    use halfcar_trainer::search::{Algo, SearchConfig};
    let p = Problem::new(40, Kind::Ellipsoid(1e3), true, 7);
    let run = |algo: Algo, restore_at: Option<usize>| -> Vec<Vec<f64>> {
        let search = SearchConfig { algo, ..SearchConfig::default() };
        let ga = GaConfig { population: 12, ..halfcar_trainer::train::Preset::neuro_ga().ga };
        let mut s = Strategy::new(&search, &ga, 40, 9, &[vec![0.0; 40]]);
        let mut seen = Vec::new();
        for g in 0..30 {
            if restore_at == Some(g) {
                let bytes = bincode::serde::encode_to_vec(&s, bincode::config::standard()).unwrap();
                s = bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap().0;
            }
            let xs = s.ask();
            // asking again without a tell gives the same individuals
            assert_eq!(s.ask(), xs);
            let f: Vec<f64> = xs.iter().map(|x| -p.f(x)).collect();
            seen.extend(xs);
            s.tell(&f);
            assert_eq!(s.generation(), g + 1);
        }
        seen.extend(s.centre());
        seen
    };
    for algo in [Algo::Ga, Algo::Cmaes, Algo::Snes, Algo::Pgpe] {
        let a = run(algo, None);
        assert_eq!(a, run(algo, None), "{algo:?}: same seed, other individuals");
        assert_eq!(a, run(algo, Some(11)), "{algo:?}: the restored state continued differently");
        // and they improve: the last generation is better than the first on average
        let mean = |xs: &[Vec<f64>]| xs.iter().map(|x| p.f(x)).sum::<f64>() / xs.len() as f64;
        assert!(mean(&a[29 * 12..30 * 12]) < 0.5 * mean(&a[..12]), "{algo:?} did not descend");
    }
}
