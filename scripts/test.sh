#!/usr/bin/env bash
# The test suite: formatting, clippy with warnings as errors, then every test with nextest
# (the conformance replay prints its per-env table). Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/mujoco.sh
mujoco_env
cargo fmt --all --check
cargo clippy --locked --workspace --all-targets -- -D warnings
# Release: the learning tests need optimised code, and main.sh builds release anyway.
cargo nextest run --release --locked --workspace "$@"
