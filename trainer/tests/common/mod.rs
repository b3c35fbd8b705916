//! What the fault tests share: the trainer binary and a training run of about a second.

/// The `halfcar-train` binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_halfcar-train");

/// `train` options of a run of about a second: 40 generations of 8 individuals on 4 roads of
/// 0.6 s, no report (the fault tests append `--out DIR`).
pub const SHORT_RUN: [&str; 15] = [
    "train",
    "--generations",
    "40",
    "--population",
    "8",
    "--roads",
    "4",
    "--train-duration",
    "0.6",
    "--set",
    "sim.duration=2",
    "--seed",
    "21",
    "--quiet",
    "--no-report",
];
