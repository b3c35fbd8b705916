//! The `halfcar-env` binary's errors: one line that names the key, the value and the range.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_halfcar-env");

/// Runs `halfcar-env args` with backtraces requested, as CI and many shells have them; returns
/// (exit code, stderr).
fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN).args(args).env("RUST_BACKTRACE", "1").output().unwrap();
    assert!(out.stdout.is_empty(), "nothing on stdout for a failed command");
    (out.status.code(), String::from_utf8(out.stderr).unwrap())
}

#[test]
fn a_config_error_is_one_line_without_a_backtrace() {
    let (code, err) = run(&["simulate", "--set", "vehicle.body_mass=0"]);
    assert_eq!(code, Some(1));
    assert_eq!(err, "Error: vehicle.body_mass = 0 is out of range: a finite number > 0 and <= 1e6\n");
}

#[test]
fn an_unknown_key_and_a_missing_file_are_named() {
    let (code, err) = run(&["config", "--set", "vehicle.body_mas=1500"]);
    assert_eq!(code, Some(1));
    assert!(err.starts_with("Error: ") && err.contains("body_mas") && err.lines().count() == 1, "{err}");
    let (code, err) = run(&["simulate", "--config", "/nonexistent/halfcar.toml"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("/nonexistent/halfcar.toml") && err.lines().count() == 1, "{err}");
}
