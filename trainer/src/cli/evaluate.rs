//! `halfcar-train evaluate` (not built yet: its issue is open).

/// Arguments of `halfcar-train evaluate`.
#[derive(clap::Args, Debug)]
pub struct EvaluateArgs {}

/// Runs the subcommand.
pub fn run(_args: EvaluateArgs) -> anyhow::Result<()> {
    anyhow::bail!("halfcar-train evaluate is not implemented yet")
}
