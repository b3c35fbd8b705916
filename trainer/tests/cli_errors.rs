//! The `halfcar-train` binary's errors: one line, no backtrace, even where backtraces are on.

use std::process::Command;

#[test]
fn a_bad_policy_is_one_line_that_lists_the_choices() {
    let out = Command::new(env!("CARGO_BIN_EXE_halfcar-train"))
        .args(["evaluate", "--policy", "/nonexistent/policy.bin"])
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.starts_with("Error: unknown policy \"/nonexistent/policy.bin\""), "{err}");
    assert!(err.contains("skyhook") && err.lines().count() == 1, "{err}");
}
