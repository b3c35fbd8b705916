//! `train --scenarios`: the GA's fitness over a weighted mix of scenarios.
//!
//! ## How the scenarios are combined
//! Each generation every individual and the passive car (the all-zero network, in the same
//! batch, so on the same roads) drive every scenario: a random one on K roads (the preset's
//! `roads`, fresh each generation, common to all), a deterministic one on its one road. Per
//! scenario `s` an individual scores the ratio of its headline metric to the passive car's,
//! `r_s = m_s / m_s,passive` (inverted for a larger-is-better metric), plus a penalty for every
//! fraction of the time it spends more than the passive car on the bump stops or with a tyre off
//! the road: `P_s = 1000 · (max(0, Δ bump_stop_fraction) + max(0, Δ tyre_liftoff_fraction))`.
//! On a random road lift-off is rare (1e-5 of the time on class C at 20 m/s) and a few roads of a
//! generation cannot estimate it, but it is the deep tail of the dynamic tyre load, and each
//! episode's minimum tyre-load ratio (total over static load, 0 in the air; on a 3 s episode of
//! class C a 2.7σ excursion, against lift-off's 4.3σ) is that tail's frequent part. So a random road adds
//! `TYRE_TAIL_PENALTY · (max(0, ρ_f,passive − ρ_f) + max(0, ρ_r,passive − ρ_r))`, ρ the mean over
//! the roads of the episodes' minimum ratios: unloading a wheel deeper than the passive car does
//! costs, a load that varies more in between does not. (Holding the load's RMS at passive's
//! instead, the proxy of a Gaussian load, cost the class C J̄ 0.729 → 0.789 on that road alone
//! with the `sensors` observation; a controller that reads the tyre deflection, the `full`
//! observation, can keep the tail without holding the RMS.)
//! A scenario's `ratio_floor` φ_s (default 0) caps the credit of its ratio: it counts as
//! `max(r_s, φ_s)`, so below φ_s × passive's headline the scenario is won and earns nothing more,
//! while its penalties still count. A floor turns a scenario from an objective into a constraint
//! (beat passive by 1 − φ_s, never raise contact or lift-off): without floors the GA spent its
//! generations where ratios have the most room, the events and the braking run (a speed hump at
//! 0.23 of passive after 2000 generations), and held class C at 0.75–0.76; with the library's
//! floors (0.9 on the events, 0.8 on the other random roads, none on class C) class C is the
//! objective and reaches 0.735 (README, "Trained to hold up").
//! Its score is the weighted mean `Σ w_s (max(r_s, φ_s) + P_s) / Σ w_s` (weights: the scenarios'
//! `weight`, or `NAME:W` on the command line), so the passive car scores exactly 1, and the GA
//! maximises 1/score as it maximises 1/J̄ on one road. A car that diverges scores
//! [`DIVERGED_RATIO`] in its scenario.
//!
//! Random roads are driven as on one road ([`Preset::train_config`]: for `neuro` 3 s after 0.5 s
//! of warm-up, 2 ms steps), with a speed profile for the scenario's whole length; a
//! deterministic road exactly as it is judged (its length, the config's step and control
//! period: it is the held-out road itself, and a kerb's contact instants depend on the step).

use super::{aggregate, higher_is_better, parse, Scenario};
use crate::eval::{Episode, Evaluator, LocalEvaluator};
use crate::mlp::NetPolicy;
use crate::run::spec::{Fitness, Preset};
use anyhow::{bail, Result};
use halfcar_env::params::Config;
use halfcar_protocol::EnvSpec;
use std::path::Path;

/// The ratio a diverged car scores in its scenario.
pub const DIVERGED_RATIO: f64 = 100.0;

/// The weight of bump-stop and lift-off time above the passive car's in the score.
pub const SAFETY_PENALTY: f64 = 1000.0;

/// The weight of a mean minimum tyre-load ratio below the passive car's on a random road.
pub const TYRE_TAIL_PENALTY: f64 = 1.5;

struct Part {
    random: bool,
    floor: f64,
    headline: String,
    weight: f64,
    eval: LocalEvaluator,
}

/// An [`Evaluator`] whose [`Episode::j`] is the scenario score of the module docs (1 = the
/// passive car; `ms` is not defined and is NaN).
pub struct ScenarioEvaluator {
    parts: Vec<Part>,
    passive: NetPolicy,
    spec: EnvSpec,
}

/// The training config of a scenario (see the module docs).
pub fn training_config(preset: &Preset, sc: &Scenario, base: &Config) -> Result<Config> {
    let cfg = sc.config(base)?;
    let mut t = preset.train_config(&cfg);
    if sc.deterministic {
        // the held-out road itself: trained at the step and control period it is judged at, so
        // that a kerb's or a pothole's contact instants are the same in training and evaluation
        t.sim = cfg.sim.clone();
    } else if cfg.road.has_profile() {
        t.sim.duration = sc.duration;
        t.sim.warmup = sc.warmup;
    }
    Ok(t)
}

impl ScenarioEvaluator {
    /// The evaluator of `scenarios` for networks of `preset` on the car of `base`; `passive` is
    /// the all-zero network of the preset's architecture.
    pub fn new(preset: &Preset, base: &Config, scenarios: &[Scenario], passive: NetPolicy) -> Result<Self> {
        if preset.fitness != Fitness::InverseJ {
            bail!("--scenarios: the fitness is the scenario score (1/score); --fitness margin is for one road");
        }
        if scenarios.is_empty() {
            bail!("--scenarios: no scenario");
        }
        let mut parts = Vec::new();
        let mut spec: Option<EnvSpec> = None;
        for sc in scenarios {
            let cfg = training_config(preset, sc, base)?;
            let eval = LocalEvaluator::new(&cfg, sc.cars(preset.roads))
                .map_err(|e| anyhow::anyhow!("scenario {:?}: {e}", sc.name))?;
            if let Some(s) = &spec {
                if s.obs_dim != eval.spec().obs_dim {
                    bail!(
                        "scenario {:?}: its observation has {} channels, not {}",
                        sc.name,
                        eval.spec().obs_dim,
                        s.obs_dim
                    );
                }
            } else {
                spec = Some(eval.spec().clone());
            }
            parts.push(Part {
                random: !sc.deterministic,
                floor: sc.ratio_floor,
                headline: sc.headline.clone(),
                weight: sc.weight,
                eval,
            });
        }
        if parts.iter().map(|p| p.weight).sum::<f64>() <= 0.0 {
            bail!("--scenarios: the weights sum to 0");
        }
        Ok(Self { parts, passive, spec: spec.expect("at least one scenario") })
    }
}

impl Evaluator for ScenarioEvaluator {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn evaluate(&mut self, policies: &mut [NetPolicy], seed: u64) -> Result<Vec<Episode>> {
        let n = policies.len();
        let mut score = vec![0.0; n];
        let wsum: f64 = self.parts.iter().map(|p| p.weight).sum();
        let mut all: Vec<NetPolicy> = policies.to_vec();
        all.push(self.passive.clone());
        for part in &mut self.parts {
            if part.weight == 0.0 {
                continue;
            }
            let h = part.headline.as_str();
            let names = [h, PART_METRICS[0], PART_METRICS[1], PART_METRICS[2], PART_METRICS[3]];
            let rows = part.eval.evaluate_cars(&mut all, seed, &names)?;
            let agg = |cars: &[Option<Vec<f64>>]| -> Option<[f64; 5]> {
                let vals: Option<Vec<&Vec<f64>>> = cars.iter().map(|c| c.as_ref()).collect();
                let vals = vals?;
                Some(std::array::from_fn(|m| {
                    let xs: Vec<f64> = vals.iter().map(|v| v[m]).collect();
                    aggregate(names[m], &xs)
                }))
            };
            let p = agg(&rows[n]).ok_or_else(|| anyhow::anyhow!("the passive car diverged in a training scenario"))?;
            for (j, s) in score.iter_mut().enumerate() {
                let r = part_score(h, part.random, part.floor, agg(&rows[j]).as_ref(), &p);
                *s += part.weight * r / wsum;
            }
        }
        Ok(score.into_iter().map(|j| Episode { j, ms: [f64::NAN; 6] }).collect())
    }
}

/// The [`ScenarioEvaluator`] of a run: `scenarios` as the run spec holds them ([`to_toml`]),
/// the passive car the all-zero network of the preset's architecture. What `halfcar-train train
/// --scenarios` evaluates its generations with, and a `halfcar-train worker` its share of them
/// (`scenario_evaluate`): the same evaluator on the same roads, so the same scores.
pub fn evaluator(preset: &Preset, base: &Config, scenarios: &str) -> Result<ScenarioEvaluator> {
    let scenarios = from_toml(scenarios)?;
    let od = halfcar_env::batch::observation_channels(&preset.train_config(base)).0.len();
    let req = preset.requirements(base);
    let passive = preset.arch.policy(od, &vec![0.0; preset.arch.genes(od)], req, "passive");
    ScenarioEvaluator::new(preset, base, &scenarios, passive)
}

/// The env spec of a scenario run's evaluator ([`ScenarioEvaluator`]'s `spec`: its first
/// scenario's training env) without building the evaluator.
pub fn spec(preset: &Preset, base: &Config, scenarios: &str) -> Result<EnvSpec> {
    let scenarios = from_toml(scenarios)?;
    let first = scenarios.first().ok_or_else(|| anyhow::anyhow!("--scenarios: no scenario"))?;
    let cfg = training_config(preset, first, base)?;
    Ok(halfcar_protocol::VecEnv::spec(&halfcar_env::BatchEnv::new(cfg, first.cars(preset.roads))?).clone())
}

/// Control steps × cars one individual drives per evaluation of a scenario run (every scenario
/// of non-zero weight, its training episode on its roads): for throughput figures.
pub fn car_steps_per_individual(preset: &Preset, base: &Config, scenarios: &str) -> Result<u64> {
    let mut n = 0;
    for sc in from_toml(scenarios)?.iter().filter(|s| s.weight != 0.0) {
        let cfg = training_config(preset, sc, base)?;
        n += cfg.sim.episode_steps() * sc.cars(preset.roads) as u64;
    }
    Ok(n)
}

/// One scenario's score of a car (see the module docs) from the metrics of [`PART_METRICS`] (its
/// headline first) against the passive car's `p`, its ratio counted at least `floor`; `None` for
/// a car that diverged.
fn part_score(headline: &str, random: bool, floor: f64, v: Option<&[f64; 5]>, p: &[f64; 5]) -> f64 {
    let Some(v) = v.filter(|v| v[0].is_finite()) else {
        return DIVERGED_RATIO;
    };
    let ratio = if higher_is_better(headline) { p[0] / v[0].max(1e-12) } else { v[0] / p[0] };
    let mut r =
        ratio.min(DIVERGED_RATIO).max(floor) + SAFETY_PENALTY * ((v[1] - p[1]).max(0.0) + (v[2] - p[2]).max(0.0));
    if random {
        r += TYRE_TAIL_PENALTY * ((p[3] - v[3]).max(0.0) + (p[4] - v[4]).max(0.0));
    }
    r
}

/// The metrics a scenario's score reads after its headline.
const PART_METRICS: [&str; 4] =
    ["bump_stop_fraction", "tyre_liftoff_fraction", "front_tyre_load_min_ratio", "rear_tyre_load_min_ratio"];

/// The TOML of scenarios in the library's form (relative files already made absolute), which
/// [`from_toml`] reads back: how a run records what it trained on.
pub fn to_toml(scenarios: &[Scenario]) -> String {
    let list: Vec<toml::Value> = scenarios
        .iter()
        .map(|s| {
            let mut t = toml::Table::new();
            t.insert("name".into(), s.name.clone().into());
            t.insert("description".into(), s.description.clone().into());
            t.insert("duration".into(), s.duration.into());
            t.insert("warmup".into(), s.warmup.into());
            t.insert("headline".into(), s.headline.clone().into());
            t.insert("metrics".into(), toml::Value::Array(s.metrics.iter().map(|m| m.clone().into()).collect()));
            t.insert("weight".into(), s.weight.into());
            t.insert("ratio_floor".into(), s.ratio_floor.into());
            if let Some(x) = s.onset {
                t.insert("onset".into(), x.into());
            }
            t.insert("road".into(), toml::Value::Table(s.road.clone()));
            toml::Value::Table(t)
        })
        .collect();
    let mut doc = toml::Table::new();
    doc.insert("scenario".into(), toml::Value::Array(list));
    toml::to_string(&doc).expect("scenarios serialise")
}

/// Reads [`to_toml`]'s text back.
pub fn from_toml(text: &str) -> Result<Vec<Scenario>> {
    parse(text, "the run's scenarios", Path::new("/"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Library;

    #[test]
    fn the_passive_network_scores_one_and_a_saturated_one_worse() {
        let mut lib = Library::builtin();
        let mut sc = lib.select(&["iso-c-20".into(), "pothole".into()]).unwrap();
        sc[0].weight = 3.0;
        let mut p = Preset::neuro_ga();
        p.roads = 2;
        let base = Config::default();
        let req = p.requirements(&base);
        let od = halfcar_env::batch::observation_channels(&p.train_config(&base)).0.len();
        let zeros = vec![0.0; p.arch.genes(od)];
        let passive = p.arch.policy(od, &zeros, req, "passive");
        let mut ev = ScenarioEvaluator::new(&p, &base, &sc, passive.clone()).unwrap();
        let wild = p.arch.policy(od, &vec![40.0; p.arch.genes(od)], req, "wild");
        let mut pols = vec![passive, wild];
        let eps = ev.evaluate(&mut pols, 7).unwrap();
        // the same network on the same roads as the reference: every ratio 1, no penalty
        assert!((eps[0].j - 1.0).abs() < 1e-15, "{}", eps[0].j);
        assert!(eps[1].j > 1.0, "{}", eps[1].j);
    }

    #[test]
    fn a_scenario_score_counts_the_tail_of_the_tyre_load_not_its_spread() {
        // headline, bump-stop fraction, lift-off fraction, front and rear mean minimum load ratio
        let p = [2.0, 1e-4, 2e-4, 0.4, 0.3];
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(part_score("J", true, 0.0, Some(&p), &p), 1.0));
        assert!(close(part_score("J", true, 0.0, Some(&[1.5, 1e-4, 2e-4, 0.45, 0.3]), &p), 0.75));
        // a wheel unloaded 0.1 deeper than the passive car's costs 0.1 on a random road only
        let deeper = [1.5, 1e-4, 2e-4, 0.3, 0.35];
        assert!(close(part_score("J", true, 0.0, Some(&deeper), &p), 0.75 + 0.1 * TYRE_TAIL_PENALTY));
        assert!(close(part_score("J", false, 0.0, Some(&deeper), &p), 0.75));
        // stop and lift-off time above passive's, never a credit below it
        let hits = [1.5, 3e-4, 1e-4, 0.4, 0.3];
        assert!(close(part_score("J", true, 0.0, Some(&hits), &p), 0.75 + 2e-4 * SAFETY_PENALTY));
        // a floor: below it no more credit, the penalties still count; above it no effect
        assert!(close(part_score("J", true, 0.8, Some(&p), &p), 1.0));
        assert!(close(part_score("J", true, 0.8, Some(&[1.5, 1e-4, 2e-4, 0.45, 0.3]), &p), 0.8));
        assert!(close(part_score("J", true, 0.8, Some(&hits), &p), 0.8 + 2e-4 * SAFETY_PENALTY));
        assert!(close(part_score("J", true, 0.8, Some(&deeper), &p), 0.8 + 0.1 * TYRE_TAIL_PENALTY));
        // larger-is-better headlines are inverted; a diverged car scores the cap
        assert!(close(
            part_score("front_tyre_load_min_ratio", false, 0.0, Some(&[1.0, 1e-4, 2e-4, 0.4, 0.3]), &p),
            2.0
        ));
        assert_eq!(part_score("J", true, 0.0, None, &p), DIVERGED_RATIO);
        assert_eq!(part_score("J", true, 0.0, Some(&[f64::NAN, 0.0, 0.0, 0.0, 0.0]), &p), DIVERGED_RATIO);
    }

    #[test]
    fn scenarios_round_trip_through_the_run_spec() {
        let mut lib = Library::builtin();
        let sc = lib.select(&["all".into()]).unwrap();
        let back = from_toml(&to_toml(&sc)).unwrap();
        assert_eq!(back.len(), sc.len());
        for (a, b) in sc.iter().zip(&back) {
            assert_eq!(
                (&a.name, &a.headline, &a.metrics, a.onset, a.weight, a.ratio_floor, &a.road),
                (&b.name, &b.headline, &b.metrics, b.onset, b.weight, b.ratio_floor, &b.road)
            );
            assert_eq!(a.config(&Config::default()).unwrap(), b.config(&Config::default()).unwrap());
        }
    }
}
