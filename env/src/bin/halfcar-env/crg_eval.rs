//! `halfcar-env crg-eval --file F` (hidden): reads lines `u v` from stdin and prints the
//! OpenCRG reader's `z(u, v)` per line as `{:.17e}` (or `NaN`), so that the Python tests can
//! compare it with the OpenCRG C library (`python-client/tests/test_crg_reader.py`).

use anyhow::{bail, Context, Result};
use clap::Args;
use halfcar_env::road::crg::Crg;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;

/// Options of `crg-eval`.
#[derive(Args, Debug, Clone)]
pub struct CrgEvalArgs {
    /// The OpenCRG file.
    #[arg(long)]
    file: PathBuf,
}

/// Evaluates every `u v` line of stdin.
pub fn run(args: CrgEvalArgs) -> Result<()> {
    let crg = Crg::open(&args.file)?;
    let stdin = std::io::stdin().lock();
    let mut out = BufWriter::new(std::io::stdout().lock());
    for (i, line) in stdin.lines().enumerate() {
        let line = line.context("reading stdin")?;
        let mut it = line.split_whitespace();
        let (Some(u), Some(v), None) = (it.next(), it.next(), it.next()) else {
            bail!("stdin line {}: {line:?}, expected `u v`", i + 1);
        };
        let u: f64 = u.parse().with_context(|| format!("stdin line {}: u = {u:?}", i + 1))?;
        let v: f64 = v.parse().with_context(|| format!("stdin line {}: v = {v:?}", i + 1))?;
        let z = crg.z(u, v);
        if z.is_nan() {
            writeln!(out, "NaN")?;
        } else {
            writeln!(out, "{z:.17e}")?;
        }
    }
    out.flush()?;
    Ok(())
}
