#!/usr/bin/env bash
# The test suite: formatting, clippy with warnings as errors, then every test with nextest
# (the conformance replay prints its per-env table). Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo fmt --all --check
cargo clippy --locked --workspace --all-targets -- -D warnings
cargo nextest run --locked --workspace "$@"
