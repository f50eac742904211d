#!/usr/bin/env bash
# MountainCar-v0, TYPE1 sparse reward, one demonstration of return -166: POfD, PPO on the
# sparse reward, and GAIL, 3 seeds each, 1M env steps; 500-episode evaluations and the
# learning curves (docs/mountaincar-sparse.png). Usage: scripts/mountaincar-sparse.sh [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/mountaincar-sparse}
cargo build --release --locked -p pofd
pofd=target/release/pofd
mkdir -p "$out"
for algo in pofd ppo gail; do
  for seed in 0 1 2; do
    dir=$out/$algo-$seed
    [ -f "$dir/final.ckpt" ] || "$pofd" train --preset mountaincar-sparse --algo "$algo" \
      --seed "$seed" --out "$dir" --quiet &
  done
  wait
  for seed in 0 1 2; do
    printf '%s seed %s: ' "$algo" "$seed"
    "$pofd" eval --checkpoint "$out/$algo-$seed/final.ckpt" --episodes 500 | head -1
  done
done | tee "$out/evaluations.txt"
"$pofd" plot "$out"/pofd-* "$out"/ppo-* "$out"/gail-* --out docs/mountaincar-sparse.png \
  --title "MountainCar-v0, TYPE1 sparse reward, one demonstration (-166)"
