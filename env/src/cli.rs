//! What the project's command-line programs (`halfcar-env`, `halfcar-train`) share.

use std::process::ExitCode;

/// The exit of a command-line program whose work returned `result`: a failure is printed as one
/// `Error: what: why` line (the causes joined by `: `) and exits with 1.
///
/// Returning the error from `main` would print it and then, wherever `RUST_BACKTRACE` is set
/// (this development sandbox, many shells), a backtrace of the CLI code under a message about a
/// config key or a range: noise for a user error. Panics, the real bugs, still print theirs.
pub fn exit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
