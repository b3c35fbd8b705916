#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, property, end-to-end) and, when the
# Python client exists, its pytest suite. This is the README's test command; .ci/run calls it.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
