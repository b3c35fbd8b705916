//! `halfcar-env`: run the half-car environment.
//!
//! * `simulate`: one episode of the passive car (or a constant action) over N cars; prints the
//!   MODEL.md §8 metrics as a table or JSON.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use halfcar_env::summary::{run_constant_action, Summary};
use halfcar_env::{params::ControlMode, BatchEnv, Config};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "halfcar-env", version, about = "The 5-DOF half-car environment of halfcar")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Config options shared by every subcommand.
#[derive(Args, Clone, Debug)]
struct ConfigArgs {
    /// TOML config file (sections vehicle, damper, road, sim, control, cost).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a config value: section.key=value (a TOML value), repeatable.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    set: Vec<String>,
}

impl ConfigArgs {
    fn load(&self) -> Result<Config> {
        Ok(Config::load(self.config.as_deref(), &self.set)?)
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Simulate one episode of the passive car (or a constant action) and print the metrics.
    Simulate {
        #[command(flatten)]
        config: ConfigArgs,
        /// Number of cars.
        #[arg(long, default_value_t = 16)]
        cars: usize,
        /// Seed of the roads (car i uses the stream seed + i).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Constant action "front,rear" in [-1, 1] for the configured control mode; without it
        /// the car is passive (control.mode = passive).
        #[arg(long, value_name = "FRONT,REAR", allow_hyphen_values = true)]
        action: Option<String>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn parse_action(s: &str) -> Result<[f32; 2]> {
    let parts: Vec<&str> = s.split(',').collect();
    anyhow::ensure!(parts.len() == 2, "--action {s:?}: expected two numbers \"front,rear\" in [-1, 1]");
    let mut a = [0.0f32; 2];
    for (i, p) in parts.iter().enumerate() {
        let v: f32 = p.trim().parse().with_context(|| format!("--action {s:?}: {p:?} is not a number"))?;
        anyhow::ensure!(
            v.is_finite() && (-1.0..=1.0).contains(&v),
            "--action {s:?}: {v} is out of range: each value must be in [-1, 1]"
        );
        a[i] = v;
    }
    Ok(a)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Simulate { config, cars, seed, action, json } => {
            let mut cfg = config.load()?;
            let action = match action {
                Some(a) => parse_action(&a)?,
                None => {
                    cfg.control.mode = ControlMode::Passive;
                    [0.0, 0.0]
                }
            };
            anyhow::ensure!(cars >= 1, "--cars {cars} is out of range: at least 1");
            let mut env = BatchEnv::new(cfg, cars)?;
            let m = run_constant_action(&mut env, seed, action)?;
            let s = Summary::from_metrics(&m, None);
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                print!("{}", s.table());
            }
        }
    }
    Ok(())
}
