//! The training pipelines behind `halfcar-train train`: neuroevolution (`neuro`: the GA, or an
//! evolution strategy of [`crate::search`] with `--algo`) and the paper's GA + backprop
//! (`ga-bp`), with checkpoints, logs and the final comparison.
//!
//! ## Fitness on common random roads
//! Every individual of generation `g` drives the same `K` roads (streams `s_g .. s_g + K`, where
//! `s_g` is a hash of the run seed and `g`): in-process, each individual gets its own `K`-car
//! [`BatchEnv`] reset with `s_g`, and the individuals are stepped in parallel on rayon; over any
//! other [`VecEnv`] one `K`-car env runs the individuals one after the other. Both give the same
//! numbers, since a car's trajectory depends only on its stream and its actions. Fresh roads each
//! generation; elites are evaluated again on them. `J̄` of an individual is the mean over its `K`
//! cars of the per-car metric `J` (time-mean cost after warm-up, docs/src/model.md §6); fitness is `1/J̄`.
//! A car that diverges scores `J = 100`.
//!
//! With `fitness = margin` ([`Fitness::Margin`], `train --fitness margin`) the fitness is instead
//! the margin over the paper's Table 1 ([`crate::table1::margin`]): the worst of the six
//! improvements over the passive car minus the paper's, the passive car driving the same K roads
//! in the same batch (a zero network is exactly passive), each RMS pooled over the K cars. The
//! finalists are then ranked by their margin on the validation roads, and the held-out margin
//! is reported beside J̄. A car that diverges makes its individual's margin −∞.
//!
//! ## Seeds
//! Training roads use streams below 2⁶¹, the finalists' validation roads `[2⁶¹, 2⁶²)`, the
//! held-out roads (final champion, passive and LQR) `[2⁶³, 2⁶³ + 2⁶⁰)`: held-out roads are never
//! seen in training.
//!
//! ## Champion
//! After the last generation the best `finalists` individuals (by last-generation fitness) are
//! evaluated on `validation_roads` further roads and the best there becomes the champion; it is
//! then evaluated on `heldout_cars` held-out roads with the config's own episode length. For an
//! evolution strategy the first two finalists are its centre (the mean of its distribution) and
//! the mean of its centres over the last quarter of the generations, then the best
//! `finalists − 2` of the last generation.
//!
//! ## Checkpoints
//! `checkpoint.bin` (bincode) holds the run's definition, the search's state (the GA's
//! population, or a strategy's mean, step sizes, paths and covariance; the generation and the
//! generator's state) and the log; it is written to a temporary file and renamed over the old
//! one, with `log.csv`, after the first generation, then after the first generation that ends
//! [`CHECKPOINT_INTERVAL_S`] or more after the last write, and at the end. A killed process
//! (even `kill -9`) loses at most that much work, and `--resume` redoes it bit for bit: a
//! generation depends only on the checkpointed state. (Both files hold the whole log, so
//! writing them every generation grew with the square of the generations: 3.5 % of the CPU
//! samples of the main job's 1600 generations, on the thread the evaluation waits for.) The checkpoint is also fsynced
//! (against power loss) at most once per [`FSYNC_INTERVAL_S`] and at the end: an fsync costs
//! ≈ 20 ms here, a third of the paper preset's whole run if done every generation.

use crate::eval::{lqr_score, preview_lqr_score};
use crate::ga::{argmax, ranking};
use crate::gdx::{self, Data, Gdx, GdxConfig};
use crate::mlp::{Activation, Mlp, MlpShape, Net, NetPolicy};
use crate::policy::{Passive, Policy, Requirements};
use crate::run::{PolicyFile, CHECKPOINT_FORMAT};
use crate::search::{Algo, Search, Strategy};
use anyhow::{bail, Context, Result};
use halfcar_env::batch::observation_channels;
use halfcar_env::params::{ControlMode, ObservationPreset};
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

// What lived in this file before evaluation (`eval`), the genome (`arch`), the env choice
// (`envs`) and the run directory (`run`) had modules of their own, re-exported so that the
// `halfcar_trainer::train::…` paths keep working.
pub use crate::arch::Arch;
pub use crate::envs::EnvChoice;
pub use crate::eval::{
    episode, episode_j, evaluate_with_fitness, heldout, heldout_episode, heldout_seed, lqr_policy, train_seed,
    validation_seed, Episode, Evaluator, LocalEvaluator, SerialEvaluator, DIVERGED_J,
};
pub use crate::policy::obs_name;
pub use crate::run::{
    write_atomic, write_atomic_sync, write_bp_log, write_log, Checkpoint, FitReport, Fitness, LogCsv, LogRow, Pipeline,
    Preset, RunSpec, Score, CHECKPOINT_INTERVAL_S, FSYNC_INTERVAL_S,
};

/// Receives progress.
pub trait Observer {
    /// The run starts (or resumes) at generation `start` of `total`; `stage` names the search
    /// and the preset (`GA neuro`, `CMA-ES neuro`, …).
    fn start(&mut self, _stage: &str, _start: usize, _total: usize) {}
    /// A generation finished.
    fn generation(&mut self, _row: &LogRow, _total: usize) {}
    /// A free-text note (stage changes).
    fn note(&mut self, _msg: &str) {}
    /// The GA finished.
    fn finish(&mut self) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// Options of one training run.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Run definition.
    pub spec: RunSpec,
    /// Output directory.
    pub out: PathBuf,
    /// Continue from `out/checkpoint.bin`.
    pub resume: bool,
    /// Stop (as if killed) after this many generations of this session; for tests.
    pub stop_after: Option<usize>,
    /// traingdx settings of the `ga-bp` pipeline.
    pub gdx: GdxConfig,
}

/// Result of a run.
#[derive(Clone, Debug)]
pub struct TrainResult {
    /// True when the run stopped early (`stop_after`).
    pub interrupted: bool,
    /// Champion genes (of the GA stage).
    pub champion: Vec<f64>,
    /// The log.
    pub log: Vec<LogRow>,
    /// Held-out scores: passive, LQR, the GA champion, and for ga-bp the network.
    pub scores: Vec<Score>,
    /// Held-out J̄ of the saved policy.
    pub heldout_j: f64,
    /// The GA champion's margin over the paper's Table 1 on the held-out roads (pp).
    pub heldout_margin: f64,
    /// The ga-bp fit.
    pub fit: Option<FitReport>,
    /// Wall seconds of the whole run (across resumes).
    pub wall_s: f64,
    /// Evaluations of individuals (episodes of K cars).
    pub evaluations: u64,
}

fn stats(f: &[f64]) -> (f64, f64) {
    let n = f.len() as f64;
    let m = f.iter().sum::<f64>() / n;
    let v = f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// The search's label and the preset's name: `GA neuro` (the GA's champion keeps its old name),
/// `CMA-ES neuro`, `SNES neuro`, `PGPE neuro`.
pub fn stage_name(p: &Preset) -> String {
    format!("{} {}", algo_label(p.search.algo), p.name)
}

/// The label of a search in tables and figures: `GA`, `CMA-ES`, `SNES`, `PGPE`.
pub fn algo_label(algo: Algo) -> &'static str {
    match algo {
        Algo::Ga => "GA",
        Algo::Cmaes => "CMA-ES",
        Algo::Snes => "SNES",
        Algo::Pgpe => "PGPE",
    }
}

/// What a run's generations are evaluated on, handed to an [`EvaluatorFactory`].
#[derive(Clone, Copy, Debug)]
pub enum Generations<'a> {
    /// One road: the training config (the preset's episode length and observation) and the
    /// roads per individual.
    Road {
        /// The training config.
        config: &'a Config,
        /// Roads per individual.
        roads: usize,
    },
    /// `--scenarios`: what [`crate::scenario::train::evaluator`] builds the
    /// [`crate::scenario::train::ScenarioEvaluator`] of.
    Scenarios {
        /// The run's base config (the car; every scenario sets its road).
        config: &'a Config,
        /// The run spec's scenarios ([`crate::scenario::train::to_toml`], weights included).
        scenarios: &'a str,
        /// The run's preset.
        preset: &'a Preset,
    },
}

/// Makes a run's generation evaluator in place of the one `spec.env` names: the Python
/// package's Ray driver passes one that sends the genes to its actors ([`train_with`]).
pub type EvaluatorFactory<'a> = &'a mut dyn FnMut(&Generations<'_>) -> Result<Box<dyn Evaluator>>;

/// Runs the GA stage (from scratch or a checkpoint) and returns the checkpoint at its end.
fn run_ga(
    opts: &TrainOptions,
    config: &Config,
    mut ck: Checkpoint,
    obs: &mut dyn Observer,
    t0: Instant,
    factory: Option<EvaluatorFactory<'_>>,
) -> Result<(Checkpoint, bool)> {
    let spec = &opts.spec;
    let p = &spec.preset;
    let tcfg = p.train_config(config);
    let req = p.requirements(config);
    let mut eval: Box<dyn Evaluator> = match (&spec.env, factory) {
        (_, Some(make)) if !spec.scenarios.is_empty() => {
            make(&Generations::Scenarios { config, scenarios: &spec.scenarios, preset: p })?
        }
        (_, Some(make)) => make(&Generations::Road { config: &tcfg, roads: p.roads })?,
        _ if !spec.scenarios.is_empty() => {
            anyhow::ensure!(spec.env == EnvChoice::Local, "--scenarios trains in-process (--env local)");
            Box::new(crate::scenario::train::evaluator(p, config, &spec.scenarios)?)
        }
        (EnvChoice::Local, None) => Box::new(LocalEvaluator::new(&tcfg, p.roads)?),
        (e, None) => Box::new(SerialEvaluator::new(e.make(&tcfg, p.roads)?)),
    };
    let total = p.ga.generations;
    // log.csv is derived from the checkpoint: a kill between the checkpoint's rename and the
    // log's left the log one generation short (found by the kill/resume test)
    let mut csv = LogCsv::new(&ck.log);
    if !ck.log.is_empty() {
        csv.write(&opts.out, true)?;
    }
    obs.start(&stage_name(p), ck.search.generation(), total);
    let mut done = 0;
    let mut last_sync = Instant::now();
    let mut last_save: Option<Instant> = None;
    while ck.champion.is_none() {
        if opts.stop_after == Some(done) {
            return Ok((ck, true));
        }
        let g = ck.search.generation();
        let genes = ck.search.ask();
        if let Some(c) = ck.search.centre().filter(|_| 4 * g >= 3 * total) {
            ck.centre_sum.resize(c.len(), 0.0);
            ck.centre_sum.iter_mut().zip(&c).for_each(|(s, c)| *s += c);
            ck.centre_count += 1;
        }
        let eps = evaluate_with_fitness(eval.as_mut(), &genes, p, req, train_seed(spec.seed, g))?;
        let (js, fit): (Vec<f64>, Vec<f64>) = eps.into_iter().unzip();
        let (mean, std) = stats(&fit);
        let best = argmax(&fit);
        ck.evaluations += genes.len() as u64;
        let row = LogRow {
            generation: g,
            best_fitness: fit[best],
            mean_fitness: mean,
            std_fitness: std,
            best_j: js[best],
            mean_j: js.iter().sum::<f64>() / js.len() as f64,
            evaluations: ck.evaluations,
            wall_s: ck.wall_s + t0.elapsed().as_secs_f64(),
            stats: ck.search.stats(),
        };
        if g + 1 >= total {
            // finalists on validation roads: the best of the last generation, and for a
            // strategy first its centre (the distribution's mean, its estimate of the best) and
            // the mean of its centres over the last quarter of the run (Polyak–Ruppert averaging:
            // a noisy search's centre wanders about the optimum by its step size)
            let order = ranking(&fit);
            let k = p.finalists.max(1);
            let mut fg: Vec<Vec<f64>> = Vec::new();
            if let Some(c) = ck.search.centre() {
                fg.push(c);
                if ck.centre_count > 1 && k > 1 {
                    fg.push(ck.centre_sum.iter().map(|s| s / ck.centre_count as f64).collect());
                }
            }
            let rest = k.saturating_sub(fg.len()).max(usize::from(fg.is_empty()));
            fg.extend(order.iter().take(rest).map(|&i| genes[i].clone()));
            let rounds = (p.validation_roads / p.roads).max(1);
            // mean fitness over the validation rounds (for 1/J̄: ranked by the mean J̄)
            let mut vf = vec![0.0; fg.len()];
            for r in 0..rounds {
                let seed = validation_seed(spec.seed) + (r * p.roads) as u64;
                let eps = evaluate_with_fitness(eval.as_mut(), &fg, p, req, seed)?;
                for (a, (j, f)) in vf.iter_mut().zip(eps) {
                    *a += (if p.fitness == Fitness::InverseJ { -j } else { f }) / rounds as f64;
                }
                ck.evaluations += fg.len() as u64;
            }
            let w = argmax(&vf);
            ck.champion = Some(fg[w].clone());
            ck.search.close();
        } else {
            ck.search.tell(&fit);
        }
        csv.push(&row);
        ck.log.push(row.clone());
        done += 1;
        // both files hold the whole log, so writing them every generation cost O(generations²):
        // 3.5 % of the main job's CPU samples (perf), on the thread the workers wait for
        let last = ck.champion.is_some() || opts.stop_after == Some(done);
        if last || last_save.is_none_or(|t| t.elapsed().as_secs_f64() >= CHECKPOINT_INTERVAL_S) {
            last_save = Some(Instant::now());
            let sync = last_sync.elapsed().as_secs_f64() >= FSYNC_INTERVAL_S || ck.champion.is_some();
            if sync {
                last_sync = Instant::now();
            }
            // saved with this generation's wall time, without cloning the state and the log
            let session_start = std::mem::replace(&mut ck.wall_s, row.wall_s);
            let saved = ck.save(&opts.out, sync);
            ck.wall_s = session_start;
            saved?;
            csv.write(&opts.out, sync)?;
        }
        obs.generation(&row, total);
    }
    obs.finish();
    Ok((ck, false))
}

/// Trains (or resumes) and writes `policy.bin`, `policy.json`, `log.csv` into `opts.out`.
pub fn train(opts: &TrainOptions, obs: &mut dyn Observer) -> Result<TrainResult> {
    train_with(opts, obs, None)
}

/// [`train`] with the generations (and the finalists' validation rounds) evaluated by the
/// evaluator `factory` makes instead of the one `opts.spec.env` names; everything else (the
/// search, seeds, finalists, checkpoints, log, held-out scores, policy file) is [`train`]'s, so
/// an evaluator that gives the same [`crate::eval::Episode`]s gives the same run to the bit.
pub fn train_with(
    opts: &TrainOptions,
    obs: &mut dyn Observer,
    factory: Option<EvaluatorFactory<'_>>,
) -> Result<TrainResult> {
    let spec = &opts.spec;
    spec.preset.validate()?;
    let config = Config::from_json_str(&spec.config_json)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    let t0 = Instant::now();
    let ck = if opts.resume {
        let ck = Checkpoint::load(&opts.out)?;
        if ck.spec != *spec {
            bail!(
                "cannot resume {}: the checkpoint was made by a different run (preset, config, seed, pipeline or env differ)",
                opts.out.display()
            );
        }
        ck
    } else {
        let p = &spec.preset;
        let od = observation_channels(&p.train_config(&config)).0.len();
        let genes = p.arch.genes(od);
        let search = Strategy::new(&p.search, &p.ga, genes, spec.seed, &[vec![0.0; genes]]);
        Checkpoint {
            format: CHECKPOINT_FORMAT,
            spec: spec.clone(),
            search,
            log: Vec::new(),
            evaluations: 0,
            wall_s: 0.0,
            champion: None,
            centre_sum: Vec::new(),
            centre_count: 0,
        }
    };
    let (ck, interrupted) = run_ga(opts, &config, ck, obs, t0, factory)?;
    let champion = ck.champion.clone().unwrap_or_default();
    let wall = |ck: &Checkpoint| ck.wall_s + t0.elapsed().as_secs_f64();
    if interrupted {
        return Ok(TrainResult {
            interrupted,
            champion,
            log: ck.log.clone(),
            scores: vec![],
            heldout_j: f64::NAN,
            heldout_margin: f64::NAN,
            fit: None,
            wall_s: wall(&ck),
            evaluations: ck.evaluations,
        });
    }
    let p = &spec.preset;
    let ecfg = p.eval_config(&config);
    let od = observation_channels(&ecfg).0.len();
    let req = p.requirements(&config);
    let mut champ = p.arch.policy(od, &champion, req, &format!("{} ({})", stage_name(p), p.arch.describe(od)));
    obs.note("evaluating on held-out roads");
    // the three held-out runs are independent (each a batch of `heldout_cars` cars, one tile
    // wide at the default 64): in-process side by side; remote sessions one after the other
    let run_champ = |c: &mut NetPolicy| heldout_episode(&spec.env, &ecfg, c, p.heldout_cars, spec.seed);
    let run_passive = || heldout_episode(&spec.env, &ecfg, &mut Passive, p.heldout_cars, spec.seed);
    let run_lqr = || lqr_score(&spec.env, &config, p.heldout_cars, spec.seed);
    let run_preview = || preview_lqr_score(&spec.env, &config, p.heldout_cars, spec.seed);
    let ((champ_j, passive_j), (lqr_j, preview_j)) = if spec.env == EnvChoice::Local {
        rayon::join(|| rayon::join(|| run_champ(&mut champ), run_passive), || rayon::join(run_lqr, run_preview))
    } else {
        ((run_champ(&mut champ), run_passive()), (run_lqr(), run_preview()))
    };
    let (champ_ep, passive_ep) = (champ_j?, passive_j?);
    let (champ_j, passive_j) = (champ_ep.j, passive_ep.j);
    let heldout_margin = champ_ep.margin(&passive_ep);
    let mut scores = vec![
        Score { name: "passive".into(), observation: "-".into(), j: Some(passive_j) },
        Score { name: "LQR".into(), observation: "full".into(), j: lqr_j },
    ];
    if config.road.rear == halfcar_env::params::RearRoad::Delayed {
        scores.push(Score { name: "preview-LQR".into(), observation: "preview_state".into(), j: preview_j });
    }
    scores.push(Score { name: champ.name.clone(), observation: obs_name(p.observation), j: Some(champ_j) });
    let scales = observation_channels(&ecfg).1;
    let (saved, saved_j, fit) = match spec.pipeline {
        Pipeline::Neuro => (champ, champ_j, None),
        Pipeline::GaBp => {
            // keep the gain too
            let gain_file = PolicyFile::new(&champ, &ecfg, &scales, spec, champ_j);
            gain_file.save(&opts.out.join("gain.bin"))?;
            obs.note("recording (body acceleration, gain force) samples and fitting 1-10-3-1 networks (traingdx)");
            let (mut nn, fit) = fit_network(&config, &champ, spec.seed, &opts.gdx)?;
            write_bp_log(&opts.out, &fit)?;
            let mut pcfg = config.clone();
            pcfg.observation = ObservationPreset::Paper;
            let nn_j = heldout(&spec.env, &pcfg, &mut nn, p.heldout_cars, spec.seed)?;
            scores.push(Score { name: nn.name.clone(), observation: "paper".into(), j: Some(nn_j) });
            (nn, nn_j, Some(fit))
        }
    };
    let scfg = match spec.pipeline {
        Pipeline::Neuro => ecfg.clone(),
        Pipeline::GaBp => {
            let mut c = config.clone();
            c.observation = ObservationPreset::Paper;
            c
        }
    };
    let sscales = observation_channels(&scfg).1;
    let mut file = PolicyFile::new(&saved, &scfg, &sscales, spec, saved_j);
    file.scores = scores.clone();
    file.save(&opts.out.join("policy.bin"))?;
    let wall_s = wall(&ck);
    let mut fin = ck.clone();
    fin.wall_s = wall_s;
    fin.save(&opts.out, true)?;
    Ok(TrainResult {
        interrupted: false,
        champion,
        log: ck.log.clone(),
        scores,
        heldout_j: saved_j,
        heldout_margin,
        fit,
        wall_s,
        evaluations: ck.evaluations,
    })
}

/// Cars recorded under the gain in `ga-bp` stage 2.
pub const RECORD_CARS: usize = 8;
/// Record one sample every this many control steps.
pub const RECORD_EVERY: usize = 10;
/// Test error above this multiple of the training error counts as over-fitting.
pub const OVERFIT_RATIO: f64 = 1.25;

/// Min–max map of a column onto [−1, 1] (MATLAB `mapminmax`): `(scale, offset)` with
/// `normalised = value · scale + offset`.
fn minmax(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let lo = v.clone().fold(f64::INFINITY, f64::min);
    let hi = v.fold(f64::NEG_INFINITY, f64::max);
    let s = if hi > lo { 2.0 / (hi - lo) } else { 1.0 };
    (s, -1.0 - lo * s)
}

/// Stages 2–3 of `ga-bp`: records (scaled body acceleration, gain action) pairs under `gain`
/// on in-process roads (the recording reads the body acceleration beside the full state, so it
/// always uses [`BatchEnv`]), normalises them to [−1, 1], fits one 1-10-3-1 network per axle on
/// 70 % of the samples with traingdx and tests it on the other 30 %.
pub fn fit_network(config: &Config, gain: &NetPolicy, seed: u64, gcfg: &GdxConfig) -> Result<(NetPolicy, FitReport)> {
    let mut fcfg = config.clone();
    fcfg.observation = ObservationPreset::Full;
    let mut env = BatchEnv::new(fcfg.clone(), RECORD_CARS)?;
    let mut pcfg = config.clone();
    pcfg.observation = ObservationPreset::Paper;
    let acc_scale = observation_channels(&pcfg).1[0];
    let spec = env.spec().clone();
    let n = RECORD_CARS;
    let mut o = vec![0.0f32; n * spec.obs_dim];
    let mut a = vec![0.0f32; n * 2];
    let (mut r, mut te, mut tr) = (vec![0.0f32; n], vec![0u8; n], vec![0u8; n]);
    // recording roads: the validation range, disjoint from training and held-out roads
    env.reset(validation_seed(seed) + (1 << 40), &mut o)?;
    let mut gain = gain.clone();
    gain.reset(&spec);
    let warm = (config.sim.warmup / spec.control_dt).round() as u64;
    let mut xs = Vec::new();
    let mut ts = Vec::new();
    for step in 0..spec.max_episode_steps {
        gain.act(&spec, &o, &mut a);
        if step >= warm && step % RECORD_EVERY as u64 == 0 {
            for c in 0..n {
                xs.push(env.accelerations(c)[0] / acc_scale);
                ts.push([a[2 * c] as f64, a[2 * c + 1] as f64]);
            }
        }
        env.step(&a, StepBuffers { obs: &mut o, rewards: &mut r, terminated: &mut te, truncated: &mut tr })?;
    }
    let m = xs.len();
    anyhow::ensure!(m >= 10, "too few samples recorded ({m}): lengthen sim.duration");
    let (xs_s, xs_o) = minmax(xs.iter().copied());
    // shuffle and split 70/30
    let mut rng = crate::ga::Rng::new(seed ^ 0x6764_7800);
    let mut idx: Vec<usize> = (0..m).collect();
    for i in (1..m).rev() {
        idx.swap(i, rng.below(i + 1));
    }
    let ntr = (m as f64 * 0.7).round() as usize;
    let shape = MlpShape::new(&[1, 10, 3, 1], Activation::Linear);
    let inits: Vec<Vec<f64>> = (0..2).map(|_| gdx::init_params(&shape, &mut rng)).collect();
    let fits: Vec<_> = (0..2usize)
        .into_par_iter()
        .map(|ax| {
            let (ts_s, ts_o) = minmax(ts.iter().map(|t| t[ax]));
            let mk = |ids: &[usize]| Data {
                x: ids.iter().map(|&i| xs[i] * xs_s + xs_o).collect(),
                t: ids.iter().map(|&i| ts[i][ax] * ts_s + ts_o).collect(),
                inputs: 1,
                outputs: 1,
            };
            let (dtr, dte) = (mk(&idx[..ntr]), mk(&idx[ntr..]));
            let mut g = Gdx::new(gcfg.clone(), &shape, inits[ax].clone(), &dtr);
            // the test error of every epoch, for the report's error curves
            let mut history = vec![(g.perf, gdx::mse(&shape, &g.params, &dte))];
            g.run_observed(&shape, &dtr, |g| history.push((g.perf, gdx::mse(&shape, &g.params, &dte))));
            let test = gdx::mse(&shape, &g.params, &dte);
            let mean = dte.t.iter().sum::<f64>() / dte.t.len() as f64;
            let var = dte.t.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / dte.t.len() as f64;
            let r2 = if var > 0.0 { 1.0 - test / var } else { 0.0 };
            let params: Vec<f32> = g.params.iter().map(|&v| v as f32).collect();
            let net = Net {
                mlp: Mlp::new(shape.clone(), params),
                inputs: vec![0],
                outputs: vec![ax],
                in_scale: vec![xs_s as f32],
                in_offset: vec![xs_o as f32],
                out_scale: vec![(1.0 / ts_s) as f32],
                out_offset: vec![(-ts_o / ts_s) as f32],
            };
            (net, (g.perf, test, r2), g.epochs, history)
        })
        .collect();
    let overfit = fits.iter().any(|f| f.1 .1 > OVERFIT_RATIO * f.1 .0);
    let report = FitReport {
        samples: m,
        axes: fits.iter().map(|f| f.1).collect(),
        epochs: fits.iter().map(|f| f.2).collect(),
        overfit,
        history: fits.iter().map(|f| f.3.clone()).collect(),
    };
    let nets = fits.into_iter().map(|f| f.0).collect();
    let req = Requirements { observation: Some(ObservationPreset::Paper), mode: Some(ControlMode::Active) };
    let mut pol = NetPolicy::new(nets, req, "GA+BP network (2 × 1-10-3-1)");
    pol.requirements.mode = Some(config.control.mode);
    pol.trained_scales = Some(vec![acc_scale]);
    Ok((pol, report))
}
