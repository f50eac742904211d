#!/usr/bin/env python3
"""The wall time of the whole of Table 1, projected from a short calibration sitting.

Reads the raw data of a `pofd reproduce` sitting (DIR/data.jsonl.gz: every run's env steps and
training seconds) and projects each env and method to Table 1's budgets (CartPole 150k,
MountainCar, InvertedDoublePendulum and Reacher 1M, Hopper, HalfCheetah and Walker2d 3M,
Humanoid 10M) times the seeds, at the calibration's seconds per env step: a run's cost per
step is nearly constant (physics, the update per batch and, off-policy, one update per step),
so the projection errs by what a short run's early phase differs (short episodes, an
off-policy memory still filling). Prints per env and method the measured steps/s and the
projected seconds, the total, and the wall time with `--parallel` runs at a time.

Usage: table1_time.py DIR/data.jsonl.gz [--seeds 5] [--parallel 2]
"""

import argparse
import gzip
import json
from collections import defaultdict

BUDGETS = {
    "CartPole-v1": 150_000,
    "MountainCar-v0": 1_000_000,
    "InvertedDoublePendulum-v4": 1_000_000,
    "Reacher-v4": 1_000_000,
    "Hopper-v4": 3_000_000,
    "HalfCheetah-v4": 3_000_000,
    "Walker2d-v4": 3_000_000,
    "Humanoid-v4": 10_000_000,
}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--parallel", type=int, default=2)
    args = p.parse_args()
    pace = defaultdict(lambda: [0, 0.0])  # (env, method) -> [env steps, seconds]
    command = None
    with gzip.open(args.data, "rt") as f:
        for line in f:
            row = json.loads(line)
            if row["kind"] == "command":
                command = row["command"]
            if row["kind"] != "run":
                continue
            r = row["result"]
            cell = pace[(row["env"], r["method"])]
            cell[0] += r["env_steps"]
            cell[1] += r["wall_s"]
    methods = sorted({m for _, m in pace})
    print(f"calibration: pofd reproduce {command}")
    print(f"projected to Table 1's budgets x {args.seeds} seeds\n")
    print(f"| env | budget | " + " | ".join(f"{m} steps/s" for m in methods)
          + " | projected s |")
    print("|---|---|" + "---|" * len(methods) + "---|")
    total = 0.0
    by_method = defaultdict(float)
    for env, budget in BUDGETS.items():
        cells, env_total = [], 0.0
        for m in methods:
            if (env, m) not in pace:
                cells.append("n/a")
                continue
            steps, seconds = pace[(env, m)]
            projected = budget * seconds / steps * args.seeds
            env_total += projected
            by_method[m] += projected
            cells.append(f"{steps / seconds:,.0f}")
        total += env_total
        print(f"| {env} | {budget:,} | " + " | ".join(cells) + f" | {env_total:,.0f} |")
    print("\nby method: " + ", ".join(f"{m} {s:,.0f} s" for m, s in sorted(by_method.items())))
    print(f"total {total:,.0f} s of runs: {total / 3600:.1f} h one at a time, "
          f"{total / 3600 / args.parallel:.1f} h {args.parallel} at a time")


if __name__ == "__main__":
    main()
