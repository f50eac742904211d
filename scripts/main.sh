#!/usr/bin/env bash
# The main job, for now: list the environments, run a short rollout benchmark of each (env
# steps/s against a bare MuJoCo loop), and train PPO on CartPole. Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --locked -p pofd
target=${CARGO_TARGET_DIR:-target}
"$target/release/pofd" envs
echo
"$target/release/pofd" bench envs --rounds 1 "$@"
echo
# PPO on CartPole-v1 in one process (about 15 s), then its 500-episode evaluation.
out=$(mktemp -d)
"$target/release/pofd" train --preset cartpole --seed 0 --out "$out"
"$target/release/pofd" eval --checkpoint "$out/final.ckpt" --episodes 500
