//! `halfcar-train worker`: a process that evaluates individuals for a driver elsewhere (a Ray
//! actor of `python -m halfcar_gym.train_ray`), with the evaluation code `halfcar-train train`
//! runs in-process ([`crate::eval::evaluate_genes`] on a [`LocalEvaluator`]), so a J̄ computed
//! here is the in-process one to the bit.
//!
//! The transport is [`halfcar_protocol::rpc`] (iceoryx2 request-response of bytes). A request
//! is one line of JSON, a `\n`, then little-endian `f64`s; so is the answer:
//!
//! | `op` | JSON fields | request f64s | answer JSON | answer f64s |
//! |---|---|---|---|---|
//! | `evaluate` | `config` (the training config), `arch` (`joint:16`, …), `roads`, `seed`, `individuals`, optional `episodes` | `individuals × genes` | `ok`, `seconds` | J̄ per individual; with `"episodes": true` 7 per individual: J̄ and the six Table 1 mean squares ([`crate::eval::Episode`]) |
//! | `heldout` | `config`, `arch`, `cars`, `seed` | one individual's genes | `ok`, `seconds` | J per car |
//! | `spec` | `config` | – | `ok`, `spec` (the env's `EnvSpec`) | – |
//! | `bench_cell` | `config` (the grid's base config), `policy`, `road`, `speed`, `seeds`, `seed` | – | `ok`, `description`, `mode`, `names` | the cell's per-car metrics, row-major |
//! | `bench_write` | `config`, `policies`, `roads`, `speeds`, `seeds`, `seed`, `runs` (per cell: `policy`, `description`, `mode`, `road`, `speed`, `names`), `wall_seconds`, `threads`, `out` | every run's metrics in `runs` order | `ok` | – |
//! | `scenario_evaluate` | `config` (the run's base config), `scenarios` (the run spec's TOML), `preset` (the run's [`Preset`]), `arch`, `seed`, `individuals` | `individuals × genes` | `ok`, `seconds` | 7 per individual: the scenario score ([`scenario::train`]) and six NaN |
//! | `scenario_spec` | `config`, `scenarios`, `preset` | – | `ok`, `spec`, `car_steps` (per individual and evaluation) | – |
//! | `scenario_plan` | `config`, `policies`, `scenarios` (`--scenarios` items), optional `scenario_file`, `seeds`, `seed` | – | `ok`, `tasks` (per run in results order: `policy`, `scenario`, `car_steps`), `car_steps`, `scenarios` | – |
//! | `scenario_run` | the grid's fields as `scenario_plan`, `policy`, `scenario` | – | `ok`, `description`, `mode`, `names`, `settling`, `car_steps` | per-car metrics row-major, then (when `settling`) the per-car settling times |
//! | `scenario_write` | the grid's fields, `runs` (per run: `policy`, `scenario`, `description`, `mode`, `names`, `settling`, `car_steps`), `wall_seconds`, `threads`, `out` | every run's values in `runs` order | `ok`, `suite` (the printed suite score), `rows` | – |
//! | `ping` | – | – | `ok`, `pid`, `threads` | – |
//!
//! A failure answers `{"ok":false,"error":"…"}`. Genes, J values and metrics travel as raw `f64`:
//! exact by construction, and 100 k genes per generation are faster to copy than to print and
//! parse.
//!
//! `bench_cell` is [`crate::bench::run_cell`], the function `halfcar-train benchmark` runs for
//! every cell; `bench_write` is [`crate::bench::write_outputs`] on the collected runs, so a grid
//! spread over workers writes the `results.csv` of the in-process grid.
//!
//! The `scenario_*` requests are `halfcar-train benchmark --scenarios` and `train --scenarios`
//! spread over workers: `scenario_plan` is [`scenario::grid::tasks`] (every policy check before any
//! simulation), `scenario_run` one task ([`scenario::run`]), `scenario_write`
//! [`scenario::grid::write_outputs`] on the collected runs; `scenario_evaluate` is a chunk of a
//! generation on [`scenario::train::evaluator`] (the passive car re-run in every chunk on the same
//! roads, so a chunk's scores are the whole generation's).
//!
//! `evaluate`: individual `j` drives roads `seed .. seed + roads` (car `j·roads + r` on stream
//! `seed + r`, [`LocalEvaluator`]), so a chunk of a generation gives the same J̄ here as the
//! whole generation in one process. `heldout`: car `i` on stream `seed + i`, as
//! [`crate::eval::episode`].

use crate::arch::Arch;
use crate::bench::{run_cell, write_outputs, Grid, GridResults, Run};
use crate::eval::{episode_cars, evaluate_genes, Evaluator, LocalEvaluator};
use crate::policy::Requirements;
use crate::run::spec::Preset;
use crate::scenario::{
    self, grid::ScenarioGrid, grid::ScenarioResults, train::ScenarioEvaluator, Library, ScenarioRun,
};
use anyhow::{Context, Result};
use halfcar_env::params::{ControlMode, RoadClass};
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{Metrics, VecEnv};
use serde::Deserialize;
use std::time::Instant;

/// One request's JSON line.
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
enum Request {
    Evaluate {
        config: serde_json::Value,
        arch: String,
        roads: usize,
        seed: u64,
        individuals: usize,
        /// Answer each individual's whole [`crate::eval::Episode`] (J̄, then the six Table 1
        /// mean squares), not J̄ alone.
        #[serde(default)]
        episodes: bool,
    },
    Heldout {
        config: serde_json::Value,
        arch: String,
        cars: usize,
        seed: u64,
    },
    Spec {
        config: serde_json::Value,
    },
    BenchCell {
        config: serde_json::Value,
        policy: String,
        road: String,
        speed: f64,
        seeds: usize,
        seed: u64,
    },
    BenchWrite {
        config: serde_json::Value,
        policies: Vec<String>,
        roads: Vec<String>,
        speeds: Vec<f64>,
        seeds: usize,
        seed: u64,
        runs: Vec<CellRun>,
        wall_seconds: f64,
        threads: usize,
        out: String,
    },
    ScenarioEvaluate {
        config: serde_json::Value,
        scenarios: String,
        preset: serde_json::Value,
        arch: String,
        seed: u64,
        individuals: usize,
    },
    ScenarioSpec {
        config: serde_json::Value,
        scenarios: String,
        preset: serde_json::Value,
    },
    ScenarioPlan {
        #[serde(flatten)]
        grid: GridRequest,
    },
    ScenarioRun {
        #[serde(flatten)]
        grid: GridRequest,
        policy: String,
        scenario: String,
    },
    ScenarioWrite {
        #[serde(flatten)]
        grid: GridRequest,
        runs: Vec<ScenarioRunHead>,
        wall_seconds: f64,
        threads: usize,
        out: String,
    },
    Ping,
}

/// A scenario grid as `halfcar-train benchmark --scenarios` takes it.
#[derive(Debug, Deserialize)]
struct GridRequest {
    config: serde_json::Value,
    policies: Vec<String>,
    /// `--scenarios` items: names, `all`, FILE.toml.
    scenarios: Vec<String>,
    scenario_file: Option<String>,
    seeds: usize,
    seed: u64,
}

impl GridRequest {
    /// What identifies the grid (every field).
    fn key(&self) -> String {
        format!(
            "{}\n{:?}\n{:?}\n{:?}\n{}\n{}",
            self.config, self.policies, self.scenarios, self.scenario_file, self.seeds, self.seed
        )
    }

    fn grid(&self) -> Result<ScenarioGrid> {
        let mut lib = Library::with_file(self.scenario_file.as_deref().map(std::path::Path::new))?;
        let items = if self.scenarios.is_empty() { vec!["all".to_string()] } else { self.scenarios.clone() };
        Ok(ScenarioGrid {
            policies: self.policies.clone(),
            scenarios: lib.select(&items)?,
            seeds: self.seeds,
            seed: self.seed,
            config: config_of(&self.config)?,
        })
    }
}

/// A (policy, scenario) run in a `scenario_write` request (its metrics, then its settling times
/// when `settling`, follow as f64).
#[derive(Debug, Deserialize)]
struct ScenarioRunHead {
    policy: String,
    scenario: String,
    description: String,
    mode: ControlMode,
    names: Vec<String>,
    settling: bool,
    car_steps: u64,
}

/// A cell's run in a `bench_write` request (its metrics follow as f64).
#[derive(Debug, Deserialize)]
struct CellRun {
    policy: String,
    description: String,
    mode: ControlMode,
    road: String,
    speed: f64,
    names: Vec<String>,
}

fn road_class(s: &str) -> Result<RoadClass> {
    RoadClass::parse(s).with_context(|| format!("road {s:?} is not an ISO 8608 class A..H"))
}

fn grid(
    config: &serde_json::Value,
    policies: Vec<String>,
    roads: &[String],
    speeds: Vec<f64>,
    seeds: usize,
    seed: u64,
) -> Result<Grid> {
    Ok(Grid {
        policies,
        roads: roads.iter().map(|r| road_class(r)).collect::<Result<_>>()?,
        speeds,
        seeds,
        seed,
        env: "local".into(),
        config: config_of(config)?,
    })
}

/// Evaluators kept between requests (one per training config and number of roads).
const MAX_EVALUATORS: usize = 4;

/// Scenario evaluators kept between requests (one per run).
const MAX_SCENARIO_EVALUATORS: usize = 2;

/// The state of a worker: evaluators (with their batches) kept between requests.
#[derive(Default)]
pub struct Worker {
    evaluators: Vec<(String, LocalEvaluator)>,
    scenario_evaluators: Vec<(String, ScenarioEvaluator)>,
    /// The last scenario grid read (parsing the library checks every scenario's road, a few
    /// ms: more than a short event's run, and a grid's runs all name the same grid).
    grid: Option<(String, ScenarioGrid)>,
}

fn preset_of(v: &serde_json::Value) -> Result<Preset> {
    serde_json::from_value(v.clone()).context("the request's preset")
}

fn config_of(v: &serde_json::Value) -> Result<Config> {
    Config::from_json_str(&v.to_string()).context("the request's config")
}

fn answer(json: serde_json::Value, values: &[f64]) -> Vec<u8> {
    let mut out = json.to_string().into_bytes();
    out.push(b'\n');
    out.reserve(values.len() * 8);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The entry of `cache` under `key`, made by `make` when it is not there; the oldest entry makes
/// room once `cache` holds `max`.
fn cached<T>(
    cache: &mut Vec<(String, T)>,
    key: String,
    max: usize,
    make: impl FnOnce() -> Result<T>,
) -> Result<&mut T> {
    let i = match cache.iter().position(|(k, _)| *k == key) {
        Some(i) => i,
        None => {
            let v = make()?;
            if cache.len() >= max {
                cache.remove(0);
            }
            cache.push((key, v));
            cache.len() - 1
        }
    };
    Ok(&mut cache[i].1)
}

/// The request's `individuals` rows of `genes` f64 each.
fn gene_rows(bytes: &[u8], individuals: usize, genes: usize, what: &str) -> Result<Vec<Vec<f64>>> {
    let flat = f64s(bytes, individuals * genes, what)?;
    Ok(flat.chunks(genes.max(1)).map(<[f64]>::to_vec).collect())
}

/// The grid's scenario `name` (`what` names the request's item in the error).
fn grid_scenario<'a>(g: &'a ScenarioGrid, name: &str, what: &str) -> Result<&'a scenario::Scenario> {
    g.scenarios.iter().find(|s| s.name == name).with_context(|| format!("{what} {name:?} is not one of the grid's"))
}

fn f64s(bytes: &[u8], want: usize, what: &str) -> Result<Vec<f64>> {
    anyhow::ensure!(
        bytes.len() == want * 8,
        "{what}: expected {want} f64 ({} bytes) after the JSON line, got {} bytes",
        want * 8,
        bytes.len()
    );
    Ok(bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
}

impl Worker {
    /// A worker with no evaluator yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Answers one request (never fails: an error becomes `{"ok":false,"error":…}`).
    pub fn handle(&mut self, request: &[u8]) -> Vec<u8> {
        match self.try_handle(request) {
            Ok(a) => a,
            Err(e) => answer(serde_json::json!({"ok": false, "error": format!("{e:#}")}), &[]),
        }
    }

    fn evaluator(&mut self, config: &serde_json::Value, roads: usize) -> Result<&mut LocalEvaluator> {
        cached(&mut self.evaluators, format!("{config}\n{roads}"), MAX_EVALUATORS, || {
            LocalEvaluator::new(&config_of(config)?, roads)
        })
    }

    fn scenario_evaluator(
        &mut self,
        config: &serde_json::Value,
        scenarios: &str,
        preset: &serde_json::Value,
    ) -> Result<&mut ScenarioEvaluator> {
        let key = format!("{config}\n{preset}\n{scenarios}");
        cached(&mut self.scenario_evaluators, key, MAX_SCENARIO_EVALUATORS, || {
            scenario::train::evaluator(&preset_of(preset)?, &config_of(config)?, scenarios)
        })
    }

    fn scenario_grid(&mut self, g: &GridRequest) -> Result<ScenarioGrid> {
        let key = g.key();
        match &self.grid {
            Some((k, grid)) if *k == key => Ok(grid.clone()),
            _ => {
                let grid = g.grid()?;
                self.grid = Some((key, grid.clone()));
                Ok(grid)
            }
        }
    }

    fn try_handle(&mut self, request: &[u8]) -> Result<Vec<u8>> {
        let t0 = Instant::now();
        let nl = request.iter().position(|&b| b == b'\n').unwrap_or(request.len());
        let req: Request = serde_json::from_slice(&request[..nl]).context("the request's JSON line")?;
        let rest = request.get(nl + 1..).unwrap_or(&[]);
        match req {
            Request::Ping => Ok(answer(
                serde_json::json!({"ok": true, "pid": std::process::id(), "threads": rayon::current_num_threads()}),
                &[],
            )),
            Request::Spec { config } => {
                let env = BatchEnv::new(config_of(&config)?, 1)?;
                Ok(answer(serde_json::json!({"ok": true, "spec": env.spec()}), &[]))
            }
            Request::Evaluate { config, arch, roads, seed, individuals, episodes } => {
                anyhow::ensure!(roads >= 1, "roads = 0 is out of range: at least 1");
                let arch = Arch::parse(&arch)?;
                let cfg = config_of(&config)?;
                let req = Requirements { observation: Some(cfg.observation), mode: Some(cfg.control.mode) };
                let ev = self.evaluator(&config, roads)?;
                let genes = gene_rows(rest, individuals, arch.genes(ev.spec().obs_dim), "evaluate")?;
                let eps = evaluate_genes(ev, &arch, &genes, req, "worker", seed)?;
                let values: Vec<f64> = if episodes {
                    eps.iter().flat_map(|e| std::iter::once(e.j).chain(e.ms)).collect()
                } else {
                    eps.iter().map(|e| e.j).collect()
                };
                Ok(answer(serde_json::json!({"ok": true, "seconds": t0.elapsed().as_secs_f64()}), &values))
            }
            Request::BenchCell { config, policy, road, speed, seeds, seed } => {
                anyhow::ensure!(seeds >= 1, "seeds = 0 is out of range: at least 1");
                let g = grid(&config, vec![policy.clone()], std::slice::from_ref(&road), vec![speed], seeds, seed)?;
                let run = run_cell(&g, &policy, g.roads[0], speed, None)?;
                let json = serde_json::json!({"ok": true, "description": run.description, "mode": run.mode,
                    "names": run.metrics.names, "seconds": t0.elapsed().as_secs_f64()});
                Ok(answer(json, &run.metrics.values))
            }
            Request::BenchWrite { config, policies, roads, speeds, seeds, seed, runs, wall_seconds, threads, out } => {
                let g = grid(&config, policies, &roads, speeds, seeds, seed)?;
                let total: usize = runs.iter().map(|r| r.names.len() * seeds).sum();
                let values = f64s(rest, total, "bench_write")?;
                let mut off = 0;
                let mut cells = Vec::with_capacity(runs.len());
                for r in runs {
                    let k = r.names.len() * seeds;
                    cells.push(Run {
                        policy: r.policy,
                        description: r.description,
                        mode: r.mode,
                        road: road_class(&r.road)?,
                        speed: r.speed,
                        metrics: Metrics { names: r.names, num_envs: seeds, values: values[off..off + k].to_vec() },
                    });
                    off += k;
                }
                let car_steps = g.car_steps();
                let results = GridResults { grid: g, runs: cells, wall_seconds, car_steps, threads };
                write_outputs(&results, std::path::Path::new(&out))?;
                Ok(answer(serde_json::json!({"ok": true}), &[]))
            }
            Request::ScenarioEvaluate { config, scenarios, preset, arch, seed, individuals } => {
                let arch = Arch::parse(&arch)?;
                let p = preset_of(&preset)?;
                anyhow::ensure!(arch == p.arch, "arch {} is not the preset's ({})", arch.spec(), p.arch.spec());
                let req = p.requirements(&config_of(&config)?);
                let ev = self.scenario_evaluator(&config, &scenarios, &preset)?;
                let genes = gene_rows(rest, individuals, arch.genes(ev.spec().obs_dim), "scenario_evaluate")?;
                // the preset's name, as `train` names its networks (evaluate_with_fitness)
                let eps = evaluate_genes(ev, &arch, &genes, req, &p.name, seed)?;
                let values: Vec<f64> = eps.iter().flat_map(|e| std::iter::once(e.j).chain(e.ms)).collect();
                Ok(answer(serde_json::json!({"ok": true, "seconds": t0.elapsed().as_secs_f64()}), &values))
            }
            Request::ScenarioSpec { config, scenarios, preset } => {
                let (p, cfg) = (preset_of(&preset)?, config_of(&config)?);
                let spec = scenario::train::spec(&p, &cfg, &scenarios)?;
                let car_steps = scenario::train::car_steps_per_individual(&p, &cfg, &scenarios)?;
                Ok(answer(serde_json::json!({"ok": true, "spec": spec, "car_steps": car_steps}), &[]))
            }
            Request::ScenarioPlan { grid } => {
                let g = self.scenario_grid(&grid)?;
                let mut tasks = Vec::new();
                for (p, s) in scenario::grid::tasks(&g)? {
                    let steps = s.config(&g.config)?.sim.episode_steps() * s.cars(g.seeds) as u64;
                    tasks.push(serde_json::json!({"policy": p, "scenario": s.name, "car_steps": steps}));
                }
                let json = serde_json::json!({"ok": true, "tasks": tasks, "car_steps": g.car_steps()?,
                    "scenarios": g.scenarios.iter().map(|s| s.name.clone()).collect::<Vec<_>>()});
                Ok(answer(json, &[]))
            }
            Request::ScenarioRun { grid, policy, scenario } => {
                let g = self.scenario_grid(&grid)?;
                let sc = grid_scenario(&g, &scenario, "scenario")?;
                anyhow::ensure!(g.seeds >= 1, "seeds = 0 is out of range: at least 1");
                let run = scenario::run(&policy, sc, &g.config, g.seeds, g.seed, &mut |_| {})?;
                let json = serde_json::json!({"ok": true, "description": run.description, "mode": run.mode,
                    "names": run.metrics.names, "settling": !run.settling.is_empty(), "car_steps": run.car_steps,
                    "seconds": t0.elapsed().as_secs_f64()});
                let values: Vec<f64> = run.metrics.values.iter().chain(&run.settling).copied().collect();
                Ok(answer(json, &values))
            }
            Request::ScenarioWrite { grid, runs, wall_seconds, threads, out } => {
                let g = self.scenario_grid(&grid)?;
                let mut want = 0;
                let mut shapes = Vec::with_capacity(runs.len());
                for r in &runs {
                    let sc = grid_scenario(&g, &r.scenario, "run of scenario")?;
                    let cars = sc.cars(g.seeds);
                    shapes.push(cars);
                    want += cars * (r.names.len() + usize::from(r.settling));
                }
                let values = f64s(rest, want, "scenario_write")?;
                let mut off = 0;
                let mut out_runs = Vec::with_capacity(runs.len());
                for (r, cars) in runs.into_iter().zip(shapes) {
                    let k = cars * r.names.len();
                    let metrics = Metrics { names: r.names, num_envs: cars, values: values[off..off + k].to_vec() };
                    off += k;
                    let settling = if r.settling { values[off..off + cars].to_vec() } else { vec![] };
                    off += settling.len();
                    out_runs.push(ScenarioRun {
                        policy: r.policy,
                        description: r.description,
                        mode: r.mode,
                        scenario: r.scenario,
                        metrics,
                        settling,
                        car_steps: r.car_steps,
                    });
                }
                let car_steps = g.car_steps()?;
                let results = ScenarioResults { grid: g, runs: out_runs, wall_seconds, car_steps, threads };
                let written = scenario::grid::write_outputs(&results, std::path::Path::new(&out))?;
                Ok(answer(
                    serde_json::json!({"ok": true, "suite": written.suite.lines(), "rows": written.rows.len()}),
                    &[],
                ))
            }
            Request::Heldout { config, arch, cars, seed } => {
                anyhow::ensure!(cars >= 1, "cars = 0 is out of range: at least 1");
                let arch = Arch::parse(&arch)?;
                let cfg = config_of(&config)?;
                let req = Requirements { observation: Some(cfg.observation), mode: Some(cfg.control.mode) };
                let mut env = BatchEnv::new(cfg, cars)?;
                let od = env.spec().obs_dim;
                let genes = f64s(rest, arch.genes(od), "heldout")?;
                let mut policy = arch.policy(od, &genes, req, "worker");
                let js: Vec<f64> = episode_cars(&mut env, &mut policy, seed)?.iter().map(|e| e.j).collect();
                Ok(answer(serde_json::json!({"ok": true, "seconds": t0.elapsed().as_secs_f64()}), &js))
            }
        }
    }
}
