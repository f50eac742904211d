#!/usr/bin/env bash
# The main job: `pofd up` on the embedded default preset (POfD on CartPole-v1 with the
# paper's TYPE2 sparse reward, from one poor demonstration of dense return 48): a demo store,
# a learner and actor processes on this host over shared memory; then evaluates the policy.
# Installs what is missing first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/mujoco.sh
mujoco_env
cargo build --release --locked -p pofd
target=${CARGO_TARGET_DIR:-target}
pofd=$target/release/pofd
"$pofd" envs
echo
out=${1:-runs/main-$(date +%Y%m%d-%H%M%S)}
"$pofd" up --out "$out" "${@:2}"
printf 'POfD on the sparse reward, 500 evaluation episodes: '
"$pofd" eval --checkpoint "$out/final.ckpt" --episodes 500
echo "run directory: $out (metrics.jsonl, learning-curve.png, final.ckpt, store/)"
