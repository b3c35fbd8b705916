//! `halfcar-train train` (not built yet: its issue is open).

/// Arguments of `halfcar-train train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {}

/// Runs the subcommand.
pub fn run(_args: TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!("halfcar-train train is not implemented yet")
}
