//! The search algorithms of `halfcar-train train --algo`: the GA ([`crate::ga::Ga`]) and three
//! evolution strategies, CMA-ES ([`cmaes`]), SNES ([`snes`]) and PGPE with ClipUp ([`pgpe`]),
//! behind one ask/tell interface ([`Search`]) that the training loop drives.
//!
//! ## Conventions
//! * Fitness is **maximised**, as the GA does: the trainer's fitness is `1/J̄` (or the Table 1
//!   margin), so a lower cost is a higher fitness. The strategies use only the ranks of the
//!   fitness values (CMA-ES its order, SNES the NES utilities, PGPE centred ranks), so `1/J̄` and
//!   `−J̄` give the same search; NaN ranks last (worst); ties keep the order of [`Search::ask`].
//! * Every random number comes from the project's seedable [`Rng`] (xoshiro256++) in the
//!   strategy's state, drawn in [`Search::ask`] on one thread: the same seed gives the same
//!   individuals whatever the thread count, and a checkpoint of the state (taken after
//!   [`Search::tell`]) continues bit for bit.
//! * The strategies start at the all-zero vector, for a network the passive controller (the GA
//!   seeds its first individual with it too), with the per-gene step size `sigma0`.
//! * A generation has the preset's `population` individuals (λ): the GA's budget, 64 × 400 in the
//!   `neuro` preset, is every algorithm's budget. The literature's default λ (CMA-ES and SNES:
//!   4 + ⌊3 ln n⌋, 19 for the 194-gene 9-16-2 network) is smaller; a larger λ averages the noise
//!   of 8 random roads per evaluation and runs as many individuals in parallel as the GA.

pub mod cmaes;
pub mod pgpe;
pub mod snes;

use crate::ga::{ranking, Ga, GaConfig, Rng};
pub use cmaes::{CmaEs, CmaesConfig, Covariance};
pub use pgpe::{Pgpe, PgpeConfig};
use serde::{Deserialize, Serialize};
pub use snes::{Snes, SnesConfig};

/// Which search algorithm trains the networks (`train --algo`, config key `search.algo`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    /// The preset's genetic algorithm ([`crate::ga`]).
    #[default]
    Ga,
    /// CMA-ES (Hansen's tutorial defaults; full covariance, or separable for many genes).
    Cmaes,
    /// Separable natural evolution strategy (Schaul et al. 2011).
    Snes,
    /// PGPE (Sehnke et al. 2010) with mirrored sampling, centred ranks and ClipUp (Toklu et al.
    /// 2020).
    Pgpe,
}

impl Algo {
    /// The name used on the command line and in the config.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ga => "ga",
            Algo::Cmaes => "cmaes",
            Algo::Snes => "snes",
            Algo::Pgpe => "pgpe",
        }
    }
}

/// The search settings: the config file's `[search]` section (`algo`) and the `[cmaes]`,
/// `[snes]` and `[pgpe]` sections (also `--set cmaes.sigma0=0.2`, `--algo cmaes`). The GA's own
/// settings are the preset's. Population and generations are the preset's for every algorithm
/// (`--population`, `--generations`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchConfig {
    /// `ga` (default), `cmaes`, `snes` or `pgpe`.
    pub algo: Algo,
    /// CMA-ES settings.
    pub cmaes: CmaesConfig,
    /// SNES settings.
    pub snes: SnesConfig,
    /// PGPE settings.
    pub pgpe: PgpeConfig,
}

impl SearchConfig {
    /// Checks the ranges of the chosen algorithm's settings for `population` individuals; the
    /// message names the key.
    pub fn validate(&self, population: usize) -> Result<(), String> {
        match self.algo {
            Algo::Ga => Ok(()),
            Algo::Cmaes => self.cmaes.validate(population),
            Algo::Snes => self.snes.validate(population),
            Algo::Pgpe => self.pgpe.validate(population),
        }
    }

    /// Parses the trainer's sections of a config table (`search`, `cmaes`, `snes`, `pgpe`; other
    /// sections are ignored), then validates. Errors name the key.
    pub fn from_table(t: &toml::Table) -> Result<Self, String> {
        let mut s = toml::Table::new();
        if let Some(v) = t.get("search") {
            let toml::Value::Table(search) = v else { return Err("`search` is not a section".into()) };
            for (k, v) in search {
                if k != "algo" {
                    return Err(format!("unknown key search.{k}: the section has only `algo`"));
                }
                s.insert(k.clone(), v.clone());
            }
        }
        for sec in ["cmaes", "snes", "pgpe"] {
            if let Some(v) = t.get(sec) {
                s.insert(sec.into(), v.clone());
            }
        }
        SearchConfig::deserialize(toml::Value::Table(s)).map_err(|e| format!("in the search settings: {e}"))
    }
}

/// The config sections read by the trainer rather than the env.
pub const SECTIONS: [&str; 4] = ["search", "cmaes", "snes", "pgpe"];

/// The ask/tell interface of a search algorithm. One generation: [`Search::ask`] for the
/// individuals' genes, evaluate them, [`Search::tell`] their fitness (higher is better, in the
/// order asked). `ask` without a `tell` in between returns the same individuals.
pub trait Search {
    /// The genes of this generation's individuals.
    fn ask(&mut self) -> Vec<Vec<f64>>;
    /// Their fitness, maximised; moves to the next generation.
    fn tell(&mut self, fitness: &[f64]);
    /// Generations told so far (0 = the first is being asked).
    fn generation(&self) -> usize;
    /// The centre of the search distribution (the strategies' current estimate of the best
    /// genes; `None` for the GA, whose population has none).
    fn centre(&self) -> Option<Vec<f64>>;
    /// The algorithm's own `log.csv` columns (name, value) after the last `tell` (empty for the
    /// GA, whose log stays as it was).
    fn stats(&self) -> Vec<(String, f64)>;
}

impl Search for Ga {
    fn ask(&mut self) -> Vec<Vec<f64>> {
        self.decoded()
    }
    fn tell(&mut self, fitness: &[f64]) {
        self.evolve(fitness)
    }
    fn generation(&self) -> usize {
        self.generation
    }
    fn centre(&self) -> Option<Vec<f64>> {
        None
    }
    fn stats(&self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

/// The state of any of the algorithms: what a checkpoint stores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Strategy {
    /// The GA.
    Ga(Ga),
    /// CMA-ES.
    Cmaes(CmaEs),
    /// SNES.
    Snes(Snes),
    /// PGPE.
    Pgpe(Pgpe),
}

impl Strategy {
    /// A fresh search over `genes` genes. The GA gets `ga` with `ga_seeds` as its first
    /// individuals (as [`Ga::new`]); the strategies take `population` from `ga` and start at
    /// the zero vector.
    pub fn new(search: &SearchConfig, ga: &GaConfig, genes: usize, seed: u64, ga_seeds: &[Vec<f64>]) -> Self {
        let lambda = ga.population;
        match search.algo {
            Algo::Ga => Strategy::Ga(Ga::new(ga.clone(), genes, seed, ga_seeds)),
            Algo::Cmaes => Strategy::Cmaes(CmaEs::new(search.cmaes.clone(), vec![0.0; genes], lambda, seed)),
            Algo::Snes => Strategy::Snes(Snes::new(search.snes.clone(), vec![0.0; genes], lambda, seed)),
            Algo::Pgpe => Strategy::Pgpe(Pgpe::new(search.pgpe.clone(), vec![0.0; genes], lambda, seed)),
        }
    }

    /// Which algorithm this is.
    pub fn algo(&self) -> Algo {
        match self {
            Strategy::Ga(_) => Algo::Ga,
            Strategy::Cmaes(_) => Algo::Cmaes,
            Strategy::Snes(_) => Algo::Snes,
            Strategy::Pgpe(_) => Algo::Pgpe,
        }
    }

    fn inner(&self) -> &dyn Search {
        match self {
            Strategy::Ga(s) => s,
            Strategy::Cmaes(s) => s,
            Strategy::Snes(s) => s,
            Strategy::Pgpe(s) => s,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Search {
        match self {
            Strategy::Ga(s) => s,
            Strategy::Cmaes(s) => s,
            Strategy::Snes(s) => s,
            Strategy::Pgpe(s) => s,
        }
    }

    /// Counts the last generation as done without a `tell` (the run ends after its evaluation):
    /// the GA's generation counter moves on as it always has, and a strategy drops its samples.
    pub fn close(&mut self) {
        match self {
            Strategy::Ga(g) => g.generation += 1,
            Strategy::Cmaes(s) => s.close(),
            Strategy::Snes(s) => s.close(),
            Strategy::Pgpe(s) => s.close(),
        }
    }
}

impl Search for Strategy {
    fn ask(&mut self) -> Vec<Vec<f64>> {
        self.inner_mut().ask()
    }
    fn tell(&mut self, fitness: &[f64]) {
        self.inner_mut().tell(fitness)
    }
    fn generation(&self) -> usize {
        self.inner().generation()
    }
    fn centre(&self) -> Option<Vec<f64>> {
        self.inner().centre()
    }
    fn stats(&self) -> Vec<(String, f64)> {
        self.inner().stats()
    }
}

/// Centred ranks (Salimans et al. 2017; Toklu et al.'s PGPE): the worst of `fitness` gets −0.5,
/// the best +0.5, evenly spaced in between (ties and NaN ordered by [`ranking`]).
pub fn centred_ranks(fitness: &[f64]) -> Vec<f64> {
    let n = fitness.len();
    let mut u = vec![0.0; n];
    if n < 2 {
        return u;
    }
    for (r, &i) in ranking(fitness).iter().enumerate() {
        // r = 0 is the fittest
        u[i] = (n - 1 - r) as f64 / (n - 1) as f64 - 0.5;
    }
    u
}

/// The NES utilities of Wierstra et al. (2014) for rank `r` (0 = fittest) of `n`:
/// `max(0, ln(n/2 + 1) − ln(r + 1)) / Σ − 1/n` (they sum to zero; the worse half all get −1/n).
pub fn nes_utilities(n: usize) -> Vec<f64> {
    let raw: Vec<f64> = (0..n).map(|r| ((n as f64 / 2.0 + 1.0).ln() - ((r + 1) as f64).ln()).max(0.0)).collect();
    let s: f64 = raw.iter().sum();
    raw.iter().map(|v| v / s - 1.0 / n as f64).collect()
}

/// `n` standard normal numbers ([`Rng::standard_normal`]).
pub(crate) fn normals(rng: &mut Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.standard_normal()).collect()
}

/// The seed of a strategy's generator: the run seed through a constant of its own, so that a
/// strategy and the GA of the same run seed do not share streams.
pub(crate) fn strategy_rng(seed: u64, tag: u64) -> Rng {
    Rng::new(seed ^ tag.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// Euclidean norm.
pub(crate) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_ranks_span_minus_a_half_to_a_half() {
        let u = centred_ranks(&[3.0, f64::NAN, 1.0, 7.0, 5.0]);
        assert_eq!(u, vec![0.0, -0.5, -0.25, 0.5, 0.25]);
        assert_eq!(centred_ranks(&[2.0]), vec![0.0]);
    }

    #[test]
    fn nes_utilities_sum_to_zero_and_favour_the_best() {
        for n in [4, 10, 64] {
            let u = nes_utilities(n);
            assert!(u.iter().sum::<f64>().abs() < 1e-12);
            assert!(u.windows(2).all(|w| w[0] >= w[1]));
            assert!(u[n - 1] == -1.0 / n as f64);
        }
    }

    #[test]
    fn search_config_reads_its_sections_and_names_bad_keys() {
        let t: toml::Table =
            "[search]\nalgo = \"pgpe\"\n[pgpe]\nmomentum = 0.5\n[road]\nspeed = 10.0\n".parse().unwrap();
        let c = SearchConfig::from_table(&t).unwrap();
        assert_eq!(c.algo, Algo::Pgpe);
        assert_eq!(c.pgpe.momentum, 0.5);
        assert_eq!(c.cmaes, CmaesConfig::default());
        let t: toml::Table = "[cmaes]\nsigma = 0.5\n".parse().unwrap();
        let e = SearchConfig::from_table(&t).unwrap_err();
        assert!(e.contains("sigma"), "{e}");
        let t: toml::Table = "[search]\nalgorithm = \"snes\"\n".parse().unwrap();
        assert!(SearchConfig::from_table(&t).unwrap_err().contains("search.algorithm"));
        let t: toml::Table = "[search]\nalgo = \"de\"\n".parse().unwrap();
        assert!(SearchConfig::from_table(&t).is_err());
    }
}
