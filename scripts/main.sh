#!/usr/bin/env bash
# The main job, for now: list the environments and run a short rollout benchmark of each
# (env steps/s against a bare MuJoCo loop). Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --locked -p pofd
target=${CARGO_TARGET_DIR:-target}
"$target/release/pofd" envs
echo
"$target/release/pofd" bench envs --rounds 1 "$@"
