//! A small genetic algorithm over flat parameter vectors: binary-coded (the paper) or real-coded.
//!
//! * Binary coding: each gene is `bits` plain binary digits mapped linearly onto `[lo, hi]`;
//!   single-point crossover applied to a pair with probability `crossover_prob`; bit-flip mutation
//!   with probability `mutation_prob` per bit.
//! * Real coding: genes are f64; uniform crossover (each gene from either parent) applied to a pair
//!   with probability `crossover_prob`; Gaussian mutation of each gene with probability
//!   `mutation_prob` and standard deviation σ(g) that falls geometrically from `sigma_start` to
//!   `sigma_end` over the run.
//! * Selection: roulette (probability ∝ fitness, the paper) or tournament of size k.
//! * Elitism: the best `elites` individuals pass unchanged into the next generation (they are
//!   evaluated again there, on that generation's roads).
//!
//! Fitness is maximised; the trainer uses `1/J̄`. The random generator is a hand-written
//! xoshiro256++ ([`Rng`]) whose state is four `u64`, so a checkpoint can store it exactly.

use serde::{Deserialize, Serialize};

/// xoshiro256++ seeded by SplitMix64: small, fast, and its state is plain data.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rng {
    /// The generator state.
    pub s: [u64; 4],
}

impl Rng {
    /// A generator seeded from `seed` through SplitMix64.
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
            halfcar_env::rng::mix64(z)
        };
        Self { s: [next(), next(), next(), next()] }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = (s[0].wrapping_add(s[3])).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// Uniform integer in `0..n` (n ≥ 1; Lemire's multiply, negligible bias for small n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Standard normal (Box–Muller, one of the pair): the GA's mutation, kept for its bits.
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Standard normal by `rand_distr`'s ziggurat (one `u64` almost always): the evolution
    /// strategies' samples, a whole generation's on the thread the evaluation waits for
    /// (Box–Muller's `ln`, `sqrt` and `cos` were 3 % of the main job's CPU samples, `perf`).
    pub fn standard_normal(&mut self) -> f64 {
        rand_distr::Distribution::sample(&rand_distr::StandardNormal, self)
    }
}

/// The generator as a `rand` source (for `rand_distr`'s distributions).
impl rand::TryRng for Rng {
    type Error = std::convert::Infallible;

    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok((self.next_u64() >> 32) as u32)
    }

    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(self.next_u64())
    }

    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        for chunk in dst.chunks_mut(8) {
            let b = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&b[..chunk.len()]);
        }
        Ok(())
    }
}

/// How genes are coded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// `bits` binary digits per gene mapped onto `[lo, hi]`.
    Binary {
        /// Bits per gene (1..=32).
        bits: u32,
        /// Value of the all-zero code.
        lo: f64,
        /// Value of the all-one code.
        hi: f64,
    },
    /// Real genes; initial population uniform in `[-init, init]`.
    Real {
        /// Half-width of the initial uniform distribution.
        init: f64,
    },
}

/// Parent selection.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// Fitness-proportional (fitness must be positive).
    Roulette,
    /// Best of `size` individuals drawn with replacement.
    Tournament {
        /// Tournament size (≥ 1).
        size: usize,
    },
}

/// GA settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaConfig {
    /// Individuals per generation.
    pub population: usize,
    /// Generations to run.
    pub generations: usize,
    /// Gene coding.
    pub encoding: Encoding,
    /// Parent selection.
    pub selection: Selection,
    /// Probability that a pair of parents is crossed (otherwise copied).
    pub crossover_prob: f64,
    /// Per-bit flip probability (binary) or per-gene mutation probability (real).
    pub mutation_prob: f64,
    /// Real coding: Gaussian mutation σ in the first generation.
    pub sigma_start: f64,
    /// Real coding: σ in the last generation (geometric schedule in between).
    pub sigma_end: f64,
    /// Individuals copied unchanged into the next generation.
    pub elites: usize,
}

impl GaConfig {
    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.population < 2 {
            return Err(format!("ga.population = {} is out of range: at least 2", self.population));
        }
        if self.generations < 1 {
            return Err("ga.generations = 0 is out of range: at least 1".into());
        }
        if self.elites >= self.population {
            return Err(format!(
                "ga.elites = {} is out of range: less than the population {}",
                self.elites, self.population
            ));
        }
        for (k, v) in [("ga.crossover_prob", self.crossover_prob), ("ga.mutation_prob", self.mutation_prob)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{k} = {v} is out of range: [0, 1]"));
            }
        }
        if let Encoding::Binary { bits, lo, hi } = self.encoding {
            if !(1..=32).contains(&bits) {
                return Err(format!("ga.bits = {bits} is out of range: 1..=32"));
            }
            if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                return Err(format!("ga.range = [{lo}, {hi}] is out of range: lo < hi"));
            }
        }
        if let Selection::Tournament { size } = self.selection {
            if size < 1 {
                return Err("ga.tournament = 0 is out of range: at least 1".into());
            }
        }
        Ok(())
    }

    /// σ of the Gaussian mutation at generation `g` (0-based).
    pub fn sigma(&self, g: usize) -> f64 {
        let t = if self.generations > 1 { g as f64 / (self.generations - 1) as f64 } else { 0.0 };
        self.sigma_start * (self.sigma_end / self.sigma_start).powf(t.min(1.0))
    }
}

/// One chromosome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Chromosome {
    /// Bits (0/1), `genes × bits` long, most significant bit first within each gene.
    Bits(Vec<u8>),
    /// Real genes.
    Real(Vec<f64>),
}

/// Encodes a real value into `bits` bits on `[lo, hi]` (nearest code, clamped).
pub fn encode_gene(v: f64, bits: u32, lo: f64, hi: f64, out: &mut [u8]) {
    let max = ((1u64 << bits) - 1) as f64;
    let code = (((v - lo) / (hi - lo)) * max).round().clamp(0.0, max) as u64;
    for (b, o) in out[..bits as usize].iter_mut().enumerate() {
        *o = ((code >> (bits as usize - 1 - b)) & 1) as u8;
    }
}

/// Decodes `bits` bits into a value on `[lo, hi]`.
pub fn decode_gene(code: &[u8], lo: f64, hi: f64) -> f64 {
    let bits = code.len() as u32;
    let v = code.iter().fold(0u64, |acc, &b| (acc << 1) | b as u64);
    lo + (hi - lo) * v as f64 / ((1u64 << bits) - 1) as f64
}

impl Chromosome {
    /// The gene values.
    pub fn decode(&self, enc: &Encoding) -> Vec<f64> {
        match (self, enc) {
            (Chromosome::Real(g), _) => g.clone(),
            (Chromosome::Bits(b), Encoding::Binary { bits, lo, hi }) => {
                b.chunks(*bits as usize).map(|c| decode_gene(c, *lo, *hi)).collect()
            }
            (Chromosome::Bits(_), Encoding::Real { .. }) => panic!("binary chromosome with a real encoding"),
        }
    }

    /// A chromosome coding `genes`.
    pub fn encode(genes: &[f64], enc: &Encoding) -> Self {
        match enc {
            Encoding::Real { .. } => Chromosome::Real(genes.to_vec()),
            Encoding::Binary { bits, lo, hi } => {
                let b = *bits as usize;
                let mut v = vec![0u8; genes.len() * b];
                for (i, g) in genes.iter().enumerate() {
                    encode_gene(*g, *bits, *lo, *hi, &mut v[i * b..(i + 1) * b]);
                }
                Chromosome::Bits(v)
            }
        }
    }
}

/// Index of the fittest individual (first on ties; NaN counts as worst).
pub fn argmax(fitness: &[f64]) -> usize {
    let mut best = 0;
    for (i, &f) in fitness.iter().enumerate() {
        if f > fitness[best] || fitness[best].is_nan() {
            best = i;
        }
    }
    best
}

/// Indices sorted from the fittest down (stable, NaN last).
pub fn ranking(fitness: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..fitness.len()).collect();
    let key = |i: usize| if fitness[i].is_nan() { f64::NEG_INFINITY } else { fitness[i] };
    idx.sort_by(|&a, &b| key(b).partial_cmp(&key(a)).unwrap());
    idx
}

/// Picks one parent index.
pub fn select(sel: Selection, fitness: &[f64], rng: &mut Rng) -> usize {
    match sel {
        Selection::Roulette => {
            let total: f64 = fitness.iter().map(|f| f.max(0.0)).sum();
            if total.is_nan() || total <= 0.0 {
                return rng.below(fitness.len());
            }
            let mut r = rng.uniform() * total;
            for (i, f) in fitness.iter().enumerate() {
                r -= f.max(0.0);
                if r < 0.0 {
                    return i;
                }
            }
            fitness.len() - 1
        }
        Selection::Tournament { size } => {
            let mut best = rng.below(fitness.len());
            for _ in 1..size {
                let c = rng.below(fitness.len());
                if fitness[c] > fitness[best] {
                    best = c;
                }
            }
            best
        }
    }
}

/// Single-point crossover of two bit strings in place (cut strictly inside).
pub fn crossover_bits(a: &mut [u8], b: &mut [u8], rng: &mut Rng) {
    if a.len() < 2 {
        return;
    }
    let cut = 1 + rng.below(a.len() - 1);
    a[cut..].swap_with_slice(&mut b[cut..]);
}

/// Uniform crossover of two real vectors in place.
pub fn crossover_real(a: &mut [f64], b: &mut [f64], rng: &mut Rng) {
    for i in 0..a.len() {
        if rng.next_u64() & 1 == 1 {
            std::mem::swap(&mut a[i], &mut b[i]);
        }
    }
}

/// Flips each bit with probability `p`.
pub fn mutate_bits(a: &mut [u8], p: f64, rng: &mut Rng) {
    for b in a.iter_mut() {
        if rng.chance(p) {
            *b ^= 1;
        }
    }
}

/// Adds N(0, σ²) to each gene with probability `p`.
pub fn mutate_real(a: &mut [f64], p: f64, sigma: f64, rng: &mut Rng) {
    for g in a.iter_mut() {
        if rng.chance(p) {
            *g += sigma * rng.normal();
        }
    }
}

/// The population and the generator: everything a checkpoint needs to continue a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ga {
    /// Settings.
    pub config: GaConfig,
    /// Genes per chromosome.
    pub genes: usize,
    /// Generation of `population` (0 = initial).
    pub generation: usize,
    /// Current population.
    pub population: Vec<Chromosome>,
    /// Generator state.
    pub rng: Rng,
}

impl Ga {
    /// A random initial population of `genes`-gene chromosomes; `seeds` (decoded gene vectors)
    /// replace the first individuals (e.g. an all-zero "passive" controller).
    pub fn new(config: GaConfig, genes: usize, seed: u64, seeds: &[Vec<f64>]) -> Self {
        let mut rng = Rng::new(seed);
        let mut population = Vec::with_capacity(config.population);
        for p in 0..config.population {
            let c = match (&config.encoding, seeds.get(p)) {
                (enc, Some(s)) => Chromosome::encode(s, enc),
                (Encoding::Binary { bits, .. }, None) => {
                    Chromosome::Bits((0..genes * *bits as usize).map(|_| (rng.next_u64() >> 63) as u8).collect())
                }
                (Encoding::Real { init }, None) => {
                    Chromosome::Real((0..genes).map(|_| (2.0 * rng.uniform() - 1.0) * init).collect())
                }
            };
            population.push(c);
        }
        Self { config, genes, generation: 0, population, rng }
    }

    /// Decoded gene vectors of the current population.
    pub fn decoded(&self) -> Vec<Vec<f64>> {
        self.population.iter().map(|c| c.decode(&self.config.encoding)).collect()
    }

    /// Breeds the next generation from the current one's `fitness` (higher is better).
    pub fn evolve(&mut self, fitness: &[f64]) {
        assert_eq!(fitness.len(), self.population.len());
        let cfg = self.config.clone();
        let n = cfg.population;
        let order = ranking(fitness);
        let mut next: Vec<Chromosome> = order.iter().take(cfg.elites).map(|&i| self.population[i].clone()).collect();
        let sigma = cfg.sigma(self.generation);
        while next.len() < n {
            let pa = select(cfg.selection, fitness, &mut self.rng);
            let pb = select(cfg.selection, fitness, &mut self.rng);
            let mut a = self.population[pa].clone();
            let mut b = self.population[pb].clone();
            let cross = self.rng.chance(cfg.crossover_prob);
            match (&mut a, &mut b) {
                (Chromosome::Bits(x), Chromosome::Bits(y)) => {
                    if cross {
                        crossover_bits(x, y, &mut self.rng);
                    }
                    mutate_bits(x, cfg.mutation_prob, &mut self.rng);
                    mutate_bits(y, cfg.mutation_prob, &mut self.rng);
                }
                (Chromosome::Real(x), Chromosome::Real(y)) => {
                    if cross {
                        crossover_real(x, y, &mut self.rng);
                    }
                    mutate_real(x, cfg.mutation_prob, sigma, &mut self.rng);
                    mutate_real(y, cfg.mutation_prob, sigma, &mut self.rng);
                }
                _ => unreachable!("mixed chromosome kinds"),
            }
            next.push(a);
            if next.len() < n {
                next.push(b);
            }
        }
        self.population = next;
        self.generation += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binary_cfg() -> GaConfig {
        GaConfig {
            population: 45,
            generations: 100,
            encoding: Encoding::Binary { bits: 12, lo: -2.0, hi: 2.0 },
            selection: Selection::Roulette,
            crossover_prob: 0.5,
            mutation_prob: 0.01,
            sigma_start: 0.1,
            sigma_end: 0.1,
            elites: 1,
        }
    }

    #[test]
    fn binary_round_trip() {
        let enc = Encoding::Binary { bits: 12, lo: -2.0, hi: 2.0 };
        let step = 4.0 / 4095.0;
        let mut rng = Rng::new(1);
        for _ in 0..1000 {
            let g: Vec<f64> = (0..7).map(|_| -2.0 + 4.0 * rng.uniform()).collect();
            let back = Chromosome::encode(&g, &enc).decode(&enc);
            for (a, b) in g.iter().zip(&back) {
                assert!((a - b).abs() <= 0.5 * step + 1e-12, "{a} → {b}");
            }
            // decoded values are exact codes: a second trip is the identity
            assert_eq!(Chromosome::encode(&back, &enc).decode(&enc), back);
        }
        assert_eq!(decode_gene(&[0; 12], -2.0, 2.0), -2.0);
        assert_eq!(decode_gene(&[1; 12], -2.0, 2.0), 2.0);
    }

    #[test]
    fn mutation_rate_is_as_configured() {
        let mut rng = Rng::new(2);
        let mut bits = vec![0u8; 200_000];
        mutate_bits(&mut bits, 0.01, &mut rng);
        let flipped = bits.iter().map(|&b| b as f64).sum::<f64>();
        // binomial(200000, 0.01): mean 2000, sd 44.5; allow 5 sd
        assert!((flipped - 2000.0).abs() < 5.0 * 44.5, "{flipped} flips");
        let mut g = vec![0.0; 100_000];
        mutate_real(&mut g, 0.1, 0.5, &mut rng);
        let moved: Vec<f64> = g.iter().copied().filter(|&v| v != 0.0).collect();
        assert!((moved.len() as f64 - 10_000.0).abs() < 5.0 * 94.9, "{} genes moved", moved.len());
        let var = moved.iter().map(|v| v * v).sum::<f64>() / moved.len() as f64;
        assert!((var.sqrt() - 0.5).abs() < 0.02, "σ = {}", var.sqrt());
    }

    #[test]
    fn crossover_rate_and_single_cut() {
        let mut cfg = binary_cfg();
        cfg.mutation_prob = 0.0;
        cfg.elites = 0;
        cfg.population = 2000;
        let genes = 4;
        let mut ga = Ga::new(cfg, genes, 3, &[]);
        // parents: all zeros and all ones, equal fitness
        for (i, c) in ga.population.iter_mut().enumerate() {
            *c = Chromosome::Bits(vec![(i % 2) as u8; genes * 12]);
        }
        let fit = vec![1.0; 2000];
        ga.evolve(&fit);
        let mut crossed = 0;
        for c in &ga.population {
            let Chromosome::Bits(b) = c else { panic!() };
            let changes = b.windows(2).filter(|w| w[0] != w[1]).count();
            assert!(changes <= 1, "single-point crossover makes at most one change");
            crossed += (changes == 1) as usize;
        }
        // a child shows a cut when crossover happened AND its parents differed (prob 1/2)
        let rate = crossed as f64 / 2000.0;
        assert!((rate - 0.25).abs() < 0.04, "crossed fraction {rate}, expected 0.5 × 0.5");
    }

    #[test]
    fn selection_pressure() {
        let mut rng = Rng::new(4);
        let fit: Vec<f64> = (1..=10).map(|i| i as f64).collect();
        let mut roulette = [0usize; 10];
        let mut tour = [0usize; 10];
        for _ in 0..110_000 {
            roulette[select(Selection::Roulette, &fit, &mut rng)] += 1;
            tour[select(Selection::Tournament { size: 3 }, &fit, &mut rng)] += 1;
        }
        // roulette: P(i) = i / 55
        for (i, &n) in roulette.iter().enumerate() {
            let p = (i + 1) as f64 / 55.0;
            let sd = (110_000.0 * p * (1.0 - p)).sqrt();
            assert!((n as f64 - 110_000.0 * p).abs() < 5.0 * sd, "roulette {i}: {n}");
        }
        // tournament of 3: P(best) = 1 − 0.9³ = 0.271, P(worst) = 0.1³ = 0.001
        assert!((tour[9] as f64 / 110_000.0 - 0.271).abs() < 0.01);
        assert!((tour[0] as f64 / 110_000.0) < 0.002);
        assert!(tour.windows(2).all(|w| w[0] < w[1]), "pressure increases with fitness: {tour:?}");
    }

    #[test]
    fn elitism_keeps_the_best() {
        let cfg = GaConfig {
            population: 20,
            generations: 50,
            encoding: Encoding::Real { init: 1.0 },
            selection: Selection::Tournament { size: 2 },
            crossover_prob: 0.9,
            mutation_prob: 1.0,
            sigma_start: 1.0,
            sigma_end: 1.0,
            elites: 2,
        };
        let mut ga = Ga::new(cfg.clone(), 3, 5, &[]);
        for _ in 0..20 {
            let genes = ga.decoded();
            let fit: Vec<f64> = genes.iter().map(|g| -g.iter().map(|x| x * x).sum::<f64>()).collect();
            let order = ranking(&fit);
            let (b0, b1) = (ga.population[order[0]].clone(), ga.population[order[1]].clone());
            ga.evolve(&fit);
            assert_eq!(ga.population[0], b0);
            assert_eq!(ga.population[1], b1);
        }
        // and the binary paper GA with one elite
        let mut ga = Ga::new(binary_cfg(), 5, 6, &[]);
        for _ in 0..20 {
            let genes = ga.decoded();
            let fit: Vec<f64> = genes.iter().map(|g| 1.0 / (1.0 + g.iter().map(|x| x * x).sum::<f64>())).collect();
            let best = ga.population[argmax(&fit)].clone();
            ga.evolve(&fit);
            assert_eq!(ga.population[0], best);
        }
    }

    #[test]
    fn ga_minimises_a_quadratic_and_is_deterministic() {
        let run = |seed| {
            let mut ga = Ga::new(binary_cfg(), 4, seed, &[]);
            let target = [0.5, -1.0, 1.5, 0.0];
            let f = |g: &Vec<f64>| 1.0 / (1.0 + g.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum::<f64>());
            for _ in 0..100 {
                let fit: Vec<f64> = ga.decoded().iter().map(f).collect();
                ga.evolve(&fit);
            }
            let fit: Vec<f64> = ga.decoded().iter().map(f).collect();
            (ga.decoded()[argmax(&fit)].clone(), fit[argmax(&fit)])
        };
        let (g, f) = run(7);
        assert!(f > 0.9, "fitness {f}, genes {g:?}");
        assert_eq!(run(7), (g, f));
    }
}
