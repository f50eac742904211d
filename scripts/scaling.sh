#!/usr/bin/env bash
# Actor scaling on a machine with many cores (ARCHITECTURE.md, the learner's threads):
# `pofd bench up --preset hopper` with N actors for N in $ACTORS, then `pofd bench learner`
# at the thread counts in $THREADS, raw output under $OUT. Prints, per N, the trained env
# steps/s and its fraction of N x the bare mj_step loop measured in the same round (a
# perfect actor would reach 1.0; the learner's share of the cores is not counted).
#
# Usage: scripts/scaling.sh                    (after scripts/setup.sh, from anywhere)
#        POFD=path/to/pofd ACTORS=1,2,4,8,15 THREADS=1,2,4 STEPS=409600 OUT=dir scripts/scaling.sh
# A machine without the network needs the binary and its MuJoCo beside it: POFD, and
# LD_LIBRARY_PATH naming the directory of libmujoco.so.2.2.2 when it is the wheel's.
set -euo pipefail
cd "$(dirname "$0")/.."
POFD=${POFD:-target/release/pofd}
ACTORS=${ACTORS:-1,2,4,8,15}
THREADS=${THREADS:-1,2,4}
STEPS=${STEPS:-409600}
ROUNDS=${ROUNDS:-2}
OUT=${OUT:-runs/scaling}
if [ ! -x "$POFD" ]; then
    if [ -e scripts/env.sh ]; then source scripts/env.sh; fi
    cargo build --release --locked -p pofd
fi
mkdir -p "$OUT"
echo "cores: $(nproc); $("$POFD" --version)" | tee "$OUT/machine.txt"
"$POFD" bench up --preset hopper --actors "$ACTORS" --steps "$STEPS" --rounds "$ROUNDS" \
    --json --quiet >"$OUT/bench-up.jsonl"
"$POFD" bench learner --preset hopper --threads "$THREADS" --rounds 3 --iterations 16 \
    --quiet | tee "$OUT/bench-learner.txt"
python3 - "$OUT/bench-up.jsonl" <<'EOF'
import json, re, statistics, sys

rows = [json.loads(line) for line in open(sys.argv[1])]
machine = next(r for r in rows if "cores" in r)
limits = machine["physics_limit_rounds"]
bare = [limit / machine["cores"] for limit in limits]  # one core's bare loop, per round
print(f"\nHopper-v4, {machine['cores']} cores; bare mj_step loop on one core, per round: "
      + ", ".join(f"{b:,.0f}" for b in bare))
print(f"{'run':<22} {'env steps/s':>12} {'of N x bare':>12}")
for r in rows:
    if "run" not in r:
        continue
    m = re.match(r"up, (\d+) actors?$", r["run"])
    n = int(m.group(1)) if m else 1
    fractions = [rate / (b * n) for rate, b in zip(r["env_steps_per_s_rounds"], bare)]
    print(f"{r['run']:<22} {r['env_steps_per_s']:>12,.0f} {statistics.median(fractions):>12.3f}")
EOF
