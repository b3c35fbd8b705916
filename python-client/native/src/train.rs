//! `halfcar_gym._native.train`: `halfcar-train train` run in this process, with each
//! generation's individuals (and the finalists' validation rounds) evaluated by a Python
//! callable, the Ray driver's dispatch over its actors.
//!
//! Everything but the episodes of the generations is the Rust trainer's own code
//! ([`halfcar_trainer::cli::train::run_with`] → [`halfcar_trainer::train::train_with`]): the
//! search (`--algo ga|cmaes|snes|pgpe`), the seeds, the finalists, `log.csv`, `checkpoint.bin`
//! and `--resume`, the held-out scores (in this process), `policy.bin` and the report. The
//! callable answers each individual's [`Episode`] (J̄ and the six Table 1 mean squares, what the
//! worker's `evaluate` op answers with `"episodes": true`), so a run whose callable sends the
//! genes to `halfcar-train worker`s is the in-process run to the bit.
//!
//! The GIL is released while Rust runs and taken back for each call; pending signals are checked
//! before and after it, so Ctrl-C stops a run at the next generation with `KeyboardInterrupt`
//! (an exception of the callable is raised by `train` as it is).

use anyhow::{bail, ensure};
use clap::Parser;
use halfcar_env::BatchEnv;
use halfcar_protocol::{EnvSpec, VecEnv};
use halfcar_trainer::arch::Arch;
use halfcar_trainer::cli::train::TrainArgs;
use halfcar_trainer::eval::{Episode, Evaluator};
use halfcar_trainer::mlp::NetPolicy;
use halfcar_trainer::policy::Requirements;
use halfcar_trainer::train::Generations;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use std::sync::{Arc, Mutex};

/// f64 values per individual in the callable's answer: J̄, then the six mean squares.
const PER_INDIVIDUAL: usize = 7;

/// `halfcar-train train`'s command line.
#[derive(Parser)]
#[command(name = "halfcar-train train", version, about = "halfcar-train train, evaluated by a Python callable")]
struct Cli {
    #[command(flatten)]
    args: TrainArgs,
}

/// A generation evaluator that hands the genes to a Python callable.
struct PyEvaluator {
    callback: Py<PyAny>,
    /// The training config as JSON (what the worker's `evaluate` op takes).
    config: String,
    roads: usize,
    spec: EnvSpec,
    /// The Python exception that stopped the run, raised again by [`train`].
    error: Arc<Mutex<Option<PyErr>>>,
}

impl PyEvaluator {
    fn call(&self, arch: &Arch, genes: &[Vec<f64>], seed: u64) -> PyResult<Vec<u8>> {
        let mut flat = Vec::with_capacity(genes.len() * genes.first().map_or(0, Vec::len) * 8);
        for v in genes.iter().flatten() {
            flat.extend_from_slice(&v.to_le_bytes());
        }
        Python::attach(|py| {
            py.check_signals()?;
            let bytes = PyBytes::new(py, &flat);
            let out = self.callback.call1(py, (&self.config, arch.spec(), self.roads, seed, genes.len(), bytes))?;
            let out = out.bind(py).cast::<PyBytes>().map_err(PyErr::from)?.as_bytes().to_vec();
            py.check_signals()?;
            Ok(out)
        })
    }
}

impl Evaluator for PyEvaluator {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn evaluate(&mut self, _policies: &mut [NetPolicy], _seed: u64) -> anyhow::Result<Vec<Episode>> {
        bail!("the Python evaluator takes genes (Evaluator::evaluate_genes), not networks")
    }
    fn evaluate_genes(
        &mut self,
        arch: &Arch,
        genes: &[Vec<f64>],
        _req: Requirements,
        _name: &str,
        seed: u64,
    ) -> anyhow::Result<Vec<Episode>> {
        let n = genes.len();
        let bytes = match self.call(arch, genes, seed) {
            Ok(b) => b,
            Err(e) => {
                let msg = e.to_string();
                *self.error.lock().expect("the error slot") = Some(e);
                bail!("the Python evaluator raised {msg}");
            }
        };
        ensure!(
            bytes.len() == n * PER_INDIVIDUAL * 8,
            "the Python evaluator answered {} bytes for {n} individuals: expected {} ({PER_INDIVIDUAL} little-endian f64 each)",
            bytes.len(),
            n * PER_INDIVIDUAL * 8
        );
        let v: Vec<f64> = bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect();
        Ok(v.chunks_exact(PER_INDIVIDUAL).map(|e| Episode { j: e[0], ms: std::array::from_fn(|i| e[1 + i]) }).collect())
    }
}

/// Runs `halfcar-train train ARGV` (without the program and subcommand names) in this process
/// and returns its exit code: 0; 1 after printing `Error: …` on stderr as the binary does; clap's
/// code for a usage error, `--help` or `--version`.
///
/// `evaluate`, when given, evaluates every generation instead of the in-process evaluator:
/// `evaluate(config_json: str, arch: str, roads: int, seed: int, individuals: int, genes: bytes)
/// -> bytes`, the genes `individuals` rows of little-endian f64, the answer 7 little-endian f64
/// per individual (J̄, then the six Table 1 mean squares: the worker's `evaluate` op with
/// `"episodes": true`). For `--scenarios` `config_json` is instead
/// `{"scenario_training": {"config": …, "scenarios": …, "preset": …}}` (the fields of the
/// worker's `scenario_evaluate` op) and the answer the scenario score, then six NaN. An exception it raises (`KeyboardInterrupt` on Ctrl-C among them)
/// ends the run and is raised here.
#[pyfunction]
#[pyo3(signature = (argv, evaluate = None))]
pub fn train(py: Python<'_>, argv: Vec<String>, evaluate: Option<Py<PyAny>>) -> PyResult<i32> {
    let cli = match Cli::try_parse_from(std::iter::once("halfcar-train train".to_string()).chain(argv)) {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return Ok(e.exit_code());
        }
    };
    let error = Arc::new(Mutex::new(None));
    let slot = error.clone();
    let result = py.detach(move || match evaluate {
        None => halfcar_trainer::cli::train::run(cli.args),
        Some(callback) => {
            let mut make = |job: &Generations<'_>| -> anyhow::Result<Box<dyn Evaluator>> {
                let (config, roads, spec) = match *job {
                    Generations::Road { config, roads } => {
                        (config.to_json(), roads, BatchEnv::new(config.clone(), roads)?.spec().clone())
                    }
                    Generations::Scenarios { config, scenarios, preset } => {
                        let base: serde_json::Value = serde_json::from_str(&config.to_json())?;
                        let job = serde_json::json!({"scenario_training": {
                            "config": base, "scenarios": scenarios, "preset": serde_json::to_value(preset)?}});
                        (
                            job.to_string(),
                            preset.roads,
                            halfcar_trainer::scenario::train::spec(preset, config, scenarios)?,
                        )
                    }
                };
                let callback = Python::attach(|py| callback.clone_ref(py));
                Ok(Box::new(PyEvaluator { callback, config, roads, spec, error: slot.clone() }))
            };
            halfcar_trainer::cli::train::run_with(cli.args, Some(&mut make))
        }
    });
    if let Some(e) = error.lock().expect("the error slot").take() {
        return Err(e);
    }
    Ok(match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("Error: {e:#}");
            1
        }
    })
}

/// First road of generation `generation`'s training roads of a run with `seed` (`train_seed`).
#[pyfunction]
pub fn train_seed(seed: u64, generation: usize) -> u64 {
    halfcar_trainer::eval::train_seed(seed, generation)
}

/// First validation road of a run (`[2⁶¹, 2⁶²)`; `validation_seed`).
#[pyfunction]
pub fn validation_seed(seed: u64) -> u64 {
    halfcar_trainer::eval::validation_seed(seed)
}

/// First held-out road of a run (`[2⁶³, 2⁶³ + 2⁶⁰)`; `heldout_seed`).
#[pyfunction]
pub fn heldout_seed(seed: u64) -> u64 {
    halfcar_trainer::eval::heldout_seed(seed)
}

/// Registers `train`, the seeds and `DIVERGED_J` in the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DIVERGED_J", halfcar_trainer::eval::DIVERGED_J)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(train_seed, m)?)?;
    m.add_function(wrap_pyfunction!(validation_seed, m)?)?;
    m.add_function(wrap_pyfunction!(heldout_seed, m)?)?;
    Ok(())
}
