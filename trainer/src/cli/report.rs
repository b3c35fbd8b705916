//! `halfcar-train report` (not built yet: its issue is open).

/// Arguments of `halfcar-train report`.
#[derive(clap::Args, Debug)]
pub struct ReportArgs {}

/// Runs the subcommand.
pub fn run(_args: ReportArgs) -> anyhow::Result<()> {
    anyhow::bail!("halfcar-train report is not implemented yet")
}
