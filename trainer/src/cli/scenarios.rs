//! `halfcar-train scenarios`: the scenario library, one line each (or the built-in file itself,
//! to start a file of your own from).
//!
//! ```text
//! halfcar-train scenarios
//! halfcar-train scenarios --scenario-file my_roads.toml
//! halfcar-train scenarios --toml > my_roads.toml
//! ```

use crate::scenario::{Library, BUILTIN};
use std::path::PathBuf;

/// Arguments of `halfcar-train scenarios`.
#[derive(clap::Args, Debug)]
pub struct ScenariosArgs {
    /// A TOML file of scenarios added to the built-in ones (the form of `--toml`'s output).
    #[arg(long)]
    pub scenario_file: Option<PathBuf>,
    /// Print the built-in library's TOML file (its header documents every key) instead.
    #[arg(long)]
    pub toml: bool,
}

/// Runs the subcommand.
pub fn run(args: ScenariosArgs) -> anyhow::Result<()> {
    if args.toml {
        print!("{BUILTIN}");
        return Ok(());
    }
    let lib = Library::with_file(args.scenario_file.as_deref())?;
    println!("{:<18} {:<6} {:>7}  {:<24} description", "name", "road", "length", "headline");
    for s in &lib.scenarios {
        println!("{}", s.line());
    }
    println!(
        "\nrandom: --seeds cars on roads common to every policy; event: a deterministic road, one car. \
         `halfcar-train scenarios --toml` prints the library's file (every key documented)."
    );
    Ok(())
}
