//! `halfcar-train benchmark` (not built yet: its issue is open).

/// Arguments of `halfcar-train benchmark`.
#[derive(clap::Args, Debug)]
pub struct BenchmarkArgs {}

/// Runs the subcommand.
pub fn run(_args: BenchmarkArgs) -> anyhow::Result<()> {
    anyhow::bail!("halfcar-train benchmark is not implemented yet")
}
