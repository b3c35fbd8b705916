//! `halfcar-train evaluate`: one policy's MODEL.md §8 metrics, J̄ and the improvement over the
//! passive car on the same roads.
//!
//! ```text
//! halfcar-train evaluate --policy lqr --cars 64 --seed 1 --json
//! halfcar-train evaluate --policy skyhook@semi_active:c=3000 --set road.class=D
//! ```

use crate::eval::evaluate;
use halfcar_env::Config;
use std::path::PathBuf;

/// Arguments of `halfcar-train evaluate`.
#[derive(clap::Args, Debug)]
pub struct EvaluateArgs {
    /// The policy: passive | skyhook | groundhook | hybrid | lqr | clipped-lqr | preview-lqr
    /// (each optionally NAME@active|@semi_active[:c=GAIN][:alpha=A], the LQRs with design weights
    /// `:body=W:pitch=W:passenger=W:travel=W:tyre=W`, per axle `front_travel=` … for preview-lqr)
    /// or a trained policy file.
    #[arg(long)]
    pub policy: String,
    /// TOML config file (MODEL.md defaults when absent).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Config overrides `section.key=value` (repeatable), e.g. `--set road.class=D`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Number of cars (episodes) evaluated in one batch.
    #[arg(long, default_value_t = 64)]
    pub cars: usize,
    /// Seed of the roads (car i uses stream seed + i; the passive reference uses the same roads).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the cars run: `local` (in-process) or `ipc:NAME` (a `halfcar-env serve --name NAME`).
    #[arg(long, default_value = "local")]
    pub env: String,
    /// Print JSON (the keys of `halfcar-env simulate --json`, plus policy, improvement_pct and
    /// J_passive) instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let config = Config::load(args.config.as_deref(), &args.set)?;
    let e = evaluate(&args.env, &config, &args.policy, args.cars, args.seed)?;
    if args.json {
        println!("{}", serde_json::to_string(&e.to_json())?);
    } else {
        print!("{}", e.table());
    }
    Ok(())
}
