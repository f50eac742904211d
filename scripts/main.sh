#!/usr/bin/env bash
# The main job, for now: list the environments, then train POfD on CartPole-v1 with the
# paper's TYPE2 sparse reward from one poor demonstration (dense return 48), next to PPO on
# the same reward, and evaluate both. Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --locked -p pofd
target=${CARGO_TARGET_DIR:-target}
pofd=$target/release/pofd
"$pofd" envs
echo
out=$(mktemp -d)
# About 25 s each.
"$pofd" train --preset cartpole-sparse --seed 0 --out "$out/pofd"
"$pofd" train --preset cartpole-sparse --algo ppo --seed 0 --out "$out/ppo"
for algo in pofd ppo; do
  printf '%s on the sparse reward: ' "$algo"
  "$pofd" eval --checkpoint "$out/$algo/final.ckpt" --episodes 500 | head -1
done
