//! What defines a run: the pipeline, the training preset and the [`RunSpec`] a resumed run must
//! match.

use crate::arch::Arch;
use crate::envs::EnvChoice;
use crate::ga::{Encoding, GaConfig, Selection};
use crate::policy::Requirements;
use crate::search::{Algo, SearchConfig};

/// The search of the main job (`halfcar-train train`'s default, [`Preset::neuro`]): the best
/// held-out J̄ at the main job's budget over seeds 0–4 (docs/src/training.md).
pub const NEURO_ALGO: Algo = Algo::Snes;

/// Generations of an evolution strategy in the `neuro` preset (the GA's 400 × 8 roads as
/// 1600 × 2).
pub const ES_GENERATIONS: usize = 1600;

/// Roads per individual and generation of an evolution strategy in the `neuro` preset.
pub const ES_ROADS: usize = 2;

/// SNES's σ₀ in the `neuro` preset (the literature's and [`crate::search::SnesConfig`]'s
/// default is 0.1).
pub const NEURO_SNES_SIGMA0: f64 = 0.2;
use anyhow::Result;
use halfcar_env::params::ObservationPreset;
use halfcar_env::Config;
use serde::{Deserialize, Serialize};

/// What the GA maximises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Fitness {
    /// `1/J̄` (the paper).
    #[default]
    InverseJ,
    /// The worst Table 1 improvement over passive minus the paper's (percentage points).
    Margin,
}

/// Which pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Pipeline {
    /// GA neuroevolution of the policy network.
    Neuro,
    /// The paper's two stages: GA-tuned linear gain, then a 1-10-3-1 network fitted by traingdx.
    GaBp,
}

/// A named set of training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// `paper`, `neuro` or `gain`.
    pub name: String,
    /// GA settings.
    pub ga: GaConfig,
    /// Network of an individual.
    pub arch: Arch,
    /// Observation preset the networks read.
    pub observation: ObservationPreset,
    /// Roads (cars) per individual and generation, K.
    pub roads: usize,
    /// Training episode length, s (held-out evaluation uses the config's `sim.duration`).
    pub train_duration: f64,
    /// Warm-up excluded from the training metrics, s.
    pub train_warmup: f64,
    /// Physics step of the training episodes, s (0: the config's `sim.dt`). RK4 at 2 ms is
    /// still accurate for this car (fastest mode, wheel hop ≈ 11 Hz: ω·Δt ≈ 0.14) and halves
    /// the cost; held-out evaluation always uses the config's step.
    pub train_dt: f64,
    /// Best individuals of the last generation re-evaluated on validation roads.
    pub finalists: usize,
    /// Validation roads per finalist (a multiple of `roads`).
    pub validation_roads: usize,
    /// Held-out roads for the champion and the baselines.
    pub heldout_cars: usize,
    /// What the GA maximises.
    #[serde(default)]
    pub fitness: Fitness,
    /// The search algorithm and its settings (`train --algo`, the config's `[search]`,
    /// `[cmaes]`, `[snes]`, `[pgpe]` sections); the default is the GA of `ga`.
    #[serde(default)]
    pub search: SearchConfig,
}

impl Preset {
    /// The paper's GA: binary coding (12 bits per weight on [−4, 4]), population 45, 100
    /// generations, crossover 0.5, bit-flip mutation 0.01, roulette selection on 1/J̄, one elite;
    /// one 1-10-3-1 network per axle reading the scaled body acceleration (observation `paper`).
    /// The paper gives neither the episode nor the number of roads: 8 roads of 1.5 s (0.3 s
    /// warm-up) per individual, integrated at 4 ms (RK4 at ω·Δt ≈ 0.28 on the wheel hop), keep
    /// the whole run near 2 s on 2 cores; one individual of the first generation is the all-zero
    /// (passive) network.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            ga: GaConfig {
                population: 45,
                generations: 100,
                encoding: Encoding::Binary { bits: 12, lo: -4.0, hi: 4.0 },
                selection: Selection::Roulette,
                crossover_prob: 0.5,
                mutation_prob: 0.01,
                sigma_start: 0.0,
                sigma_end: 0.0,
                elites: 1,
            },
            arch: Arch::PerAxle { hidden: vec![10, 3] },
            observation: ObservationPreset::Paper,
            roads: 8,
            train_duration: 1.5,
            train_warmup: 0.3,
            train_dt: 0.004,
            finalists: 5,
            validation_roads: 32,
            heldout_cars: 64,
            fitness: Fitness::InverseJ,
            search: SearchConfig::default(),
        }
    }

    /// The paper's GA settings on a linear full-state gain (stage 1 of `ga-bp`): 24 genes, 12 bits
    /// each on [−0.3, 0.3] in the normalised units of [`Arch::LinearGain`]. Range experiment
    /// (seed 0, held-out J̄ of the gain; passive 1.127): [−3, 3] → 1.125 (random gains saturate
    /// and the GA never leaves passive), [−1, 1] → 0.962, [−0.3, 0.3] → 0.876.
    pub fn gain() -> Self {
        let mut p = Self::paper();
        p.name = "gain".into();
        p.ga.encoding = Encoding::Binary { bits: 12, lo: -0.3, hi: 0.3 };
        p.arch = Arch::LinearGain;
        p.observation = ObservationPreset::Full;
        p
    }

    /// The `neuro` preset with the GA, as it was before the evolution strategies (bit for bit;
    /// `train --algo ga`): real-coded GA, tournament selection (3), 2 elites, uniform crossover
    /// 0.5, Gaussian mutation of 10 % of the genes with σ falling geometrically from 0.2 to 0.01;
    /// a 9-16-2 network on the `sensors` observation.
    ///
    /// Population and generations come from an experiment on the development VM (2 vCPU shared
    /// with other builds, release build, seed 0, held-out J̄ on 64 roads × 10 s, passive 1.127,
    /// LQR of the linear model 0.795 on this nonlinear car). Population 64, 8 roads of 3 s at 2 ms:
    ///
    /// | generations | held-out J̄ | CPU s (user) |
    /// |---|---|---|
    /// | 30  | 0.771 | 5.3  |
    /// | 60  | 0.754 | 10.4 |
    /// | 150 | 0.737 | 22.5 |
    /// | 400 | 0.729 | 66.7 |
    ///
    /// 400 generations is the first setting of the sweep that reaches J̄ ≤ 0.73. After the
    /// population-batched evaluator and the faster sigmoid (same quiet VM, no other jobs):
    /// 50 generations reach 0.755 in 3.5 s wall, 60 reach 0.754 in 4.3 s, 400 reach 0.729 in 49 s.
    pub fn neuro_ga() -> Self {
        Self {
            name: "neuro".into(),
            ga: GaConfig {
                population: 64,
                generations: 400,
                encoding: Encoding::Real { init: 0.3 },
                selection: Selection::Tournament { size: 3 },
                crossover_prob: 0.5,
                mutation_prob: 0.1,
                sigma_start: 0.2,
                sigma_end: 0.01,
                elites: 2,
            },
            arch: Arch::Joint { hidden: vec![16] },
            observation: ObservationPreset::Sensors,
            roads: 8,
            train_duration: 3.0,
            train_warmup: 0.5,
            train_dt: 0.002,
            finalists: 5,
            validation_roads: 32,
            heldout_cars: 64,
            fitness: Fitness::InverseJ,
            search: SearchConfig::default(),
        }
    }

    /// The main job, `halfcar-train train`'s default: the 9-16-2 network on `sensors` searched
    /// by [`NEURO_ALGO`] ([`Preset::neuro_with`]).
    pub fn neuro() -> Self {
        Self::neuro_with(NEURO_ALGO)
    }

    /// The `neuro` preset searched by `algo`: the GA's preset ([`Preset::neuro_ga`]) for
    /// `Algo::Ga`; for an evolution strategy the same network, population and budget (64 × 400
    /// generations × 8 roads of 3 s = 204 800 episodes) spent as [`ES_GENERATIONS`] generations
    /// of [`ES_ROADS`] roads. A strategy's update averages over its whole population, so it
    /// makes better use of more, noisier generations than the GA's selection does: seeds 0–4,
    /// held-out J̄ (docs/src/training.md has every run), CMA-ES 0.7207 at 400 × 8, 0.7177 at
    /// 1600 × 2; SNES (σ₀ 0.1) 0.7222 at 400 × 8, SNES (σ₀ 0.2) 0.7162 at 1600 × 2.
    pub fn neuro_with(algo: Algo) -> Self {
        let mut p = Self::neuro_ga();
        if algo != Algo::Ga {
            p.ga.generations = ES_GENERATIONS;
            p.roads = ES_ROADS;
            p.search.algo = algo;
            // SNES's σ₀ measured for the main job (seeds 0–4, 64 × 1600 × 2)
            p.search.snes.sigma0 = NEURO_SNES_SIGMA0;
        }
        p
    }

    /// Looks a preset up by name.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "neuro" => Some(Self::neuro()),
            "gain" => Some(Self::gain()),
            _ => None,
        }
    }

    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<()> {
        self.ga.validate().map_err(anyhow::Error::msg)?;
        self.search.validate(self.ga.population).map_err(anyhow::Error::msg)?;
        anyhow::ensure!(self.roads >= 1, "roads = 0 is out of range: at least 1");
        anyhow::ensure!(self.heldout_cars >= 1, "heldout_cars = 0 is out of range: at least 1");
        anyhow::ensure!(
            self.train_duration > self.train_warmup && self.train_warmup >= 0.0,
            "train_duration = {} is out of range: longer than train_warmup = {}",
            self.train_duration,
            self.train_warmup
        );
        Ok(())
    }

    /// The config of the training episodes.
    pub fn train_config(&self, base: &Config) -> Config {
        let mut c = base.clone();
        c.observation = self.observation;
        c.sim.duration = self.train_duration;
        c.sim.warmup = self.train_warmup;
        if self.train_dt > 0.0 {
            // the control period stays the config's, or one training step if that is longer
            let period = c.sim.control_dt();
            c.sim.dt = self.train_dt;
            c.sim.substeps = ((period / self.train_dt).round() as u32).max(1);
        }
        c
    }

    /// The config of held-out evaluation: the base config with this preset's observation.
    pub fn eval_config(&self, base: &Config) -> Config {
        let mut c = base.clone();
        c.observation = self.observation;
        c
    }

    /// What the preset's policies require: its observation preset and `config`'s control mode.
    pub fn requirements(&self, config: &Config) -> Requirements {
        Requirements { observation: Some(self.observation), mode: Some(config.control.mode) }
    }
}

/// Everything that defines a run; a resumed run must match it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Pipeline.
    pub pipeline: Pipeline,
    /// GA preset (for `ga-bp`, the stage-1 gain preset).
    pub preset: Preset,
    /// The base config as JSON.
    pub config_json: String,
    /// Run seed.
    pub seed: u64,
    /// Env choice.
    pub env: EnvChoice,
    /// The scenarios trained on (`train --scenarios`), in the library's TOML form
    /// ([`crate::scenario::train::to_toml`]); empty: the config's road.
    #[serde(default)]
    pub scenarios: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_neuro_strategies_spend_the_gas_budget_and_the_ga_is_unchanged() {
        assert_eq!(Preset::neuro_with(Algo::Ga), Preset::neuro_ga());
        let ga = Preset::neuro_ga();
        assert_eq!((ga.ga.population, ga.ga.generations, ga.roads), (64, 400, 8));
        assert_eq!(ga.search.algo, Algo::Ga);
        let p = Preset::neuro();
        assert_eq!(p.search.algo, NEURO_ALGO);
        assert_eq!(p.ga.population * p.ga.generations * p.roads, 64 * 400 * 8);
        assert_eq!(p.validation_roads % p.roads, 0, "whole validation rounds");
        for algo in [Algo::Cmaes, Algo::Snes, Algo::Pgpe] {
            let p = Preset::neuro_with(algo);
            assert_eq!((p.ga.generations, p.roads, p.search.algo), (ES_GENERATIONS, ES_ROADS, algo));
            p.validate().unwrap();
        }
    }
}
