#!/usr/bin/env python3
"""The wall time of the whole of Table 1, projected from a short calibration.

For every env and method of `pofd reproduce` (expert: the dense preset with PPO; ppo-sparse,
gail, pofd and the off-policy baseline, dqfd or ddpgfd: the sparse preset and its builtin
demonstration, as reproduce configures them), one `pofd train --steps S` run, one at a time;
each run's env steps and training seconds are its closing line's. Each is projected to Table
1's budgets (CartPole 150k; MountainCar, InvertedDoublePendulum, Reacher 1M; Hopper,
HalfCheetah, Walker2d 3M; Humanoid 10M) times the seeds at its seconds per env step: a run's
cost per step is nearly constant (physics, the update per batch, off-policy one update per
step), so the projection errs by how a short run's early phase differs (short episodes, an
off-policy memory still filling before its first update). Writes one JSON object per run to
OUT (raw results) and prints the table, the total, and the wall time at `--parallel` runs at a
time (runs of one process each use one core; two side by side on two cores each keep theirs).

Usage: table1_time.py POFD OUT.jsonl [--steps 100000] [--seeds 5] [--parallel 2]
       table1_time.py --from OUT.jsonl [--seeds 5] [--parallel 2]
"""

import argparse
import json
import re
import subprocess
import sys
import tempfile

TRAINED = re.compile(r"trained (\d+) env steps in ([\d.]+) s")

# env id, Table 1 budget, dense preset, sparse preset, off-policy baseline
ENVS = [
    ("CartPole-v1", 150_000, "cartpole", "cartpole-sparse", "dqfd"),
    ("MountainCar-v0", 1_000_000, "mountaincar", "mountaincar-sparse", "dqfd"),
    ("InvertedDoublePendulum-v4", 1_000_000, "inverteddoublependulum",
     "inverteddoublependulum-sparse", "ddpgfd"),
    ("Reacher-v4", 1_000_000, "reacher", "reacher-sparse", "ddpgfd"),
    ("Hopper-v4", 3_000_000, "hopper", "hopper-sparse", "ddpgfd"),
    ("HalfCheetah-v4", 3_000_000, "halfcheetah", "halfcheetah-sparse", "ddpgfd"),
    ("Walker2d-v4", 3_000_000, "walker2d", "walker2d-sparse", "ddpgfd"),
    ("Humanoid-v4", 10_000_000, "humanoid", "humanoid-sparse", "ddpgfd"),
]
METHODS = ["expert", "ppo-sparse", "gail", "pofd", "off-policy"]


def calibrate(pofd, out, steps, work):
    rows = []
    with open(out, "w") as f:
        for env, budget, dense, sparse, off in ENVS:
            for method in METHODS:
                preset, algo = {
                    "expert": (dense, "ppo"), "ppo-sparse": (sparse, "ppo"),
                    "gail": (sparse, "gail"), "pofd": (sparse, "pofd"),
                    "off-policy": (sparse, off),
                }[method]
                cmd = [pofd, "train", "--preset", preset, "--algo", algo, "--steps", str(steps),
                       "--seed", "0", "--out", f"{work}/{preset}-{algo}"]
                said = subprocess.run(cmd, capture_output=True, text=True)
                if said.returncode != 0:
                    sys.exit(f"{' '.join(cmd)} exited {said.returncode}:\n{said.stderr[-2000:]}")
                trained = TRAINED.findall(said.stderr + said.stdout)
                if not trained:
                    sys.exit(f"{' '.join(cmd)}: no closing line:\n{said.stderr[-2000:]}")
                row = {"env": env, "budget": budget, "method": method, "algo": algo,
                       "preset": preset, "env_steps": int(trained[-1][0]),
                       "seconds": float(trained[-1][1]), "command": " ".join(cmd[1:])}
                rows.append(row)
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(f"{env} {method}: {row['env_steps'] / row['seconds']:,.0f} env steps/s",
                      file=sys.stderr)
    return rows


def project(rows, seeds, parallel):
    cells = {(r["env"], r["method"]): r for r in rows}
    print(f"| env | budget | " + " | ".join(f"{m} steps/s" for m in METHODS)
          + f" | {seeds} seeds, projected s |")
    print("|---|---|" + "---|" * len(METHODS) + "---|")
    total, by_method = 0.0, {m: 0.0 for m in METHODS}
    for env, budget, *_ in ENVS:
        out, env_total = [], 0.0
        for m in METHODS:
            r = cells.get((env, m))
            if r is None:
                out.append("-")
                continue
            per_step = r["seconds"] / r["env_steps"]
            env_total += budget * per_step * seeds
            by_method[m] += budget * per_step * seeds
            out.append(f"{1 / per_step:,.0f}")
        total += env_total
        print(f"| {env} | {budget:,} | " + " | ".join(out) + f" | {env_total:,.0f} |")
    print("\nprojected seconds by method: "
          + ", ".join(f"{m} {s:,.0f}" for m, s in by_method.items()))
    on_policy = total - by_method["off-policy"]
    for label, seconds in (("without the off-policy column", on_policy),
                           ("with it", total)):
        print(f"{label}: {seconds:,.0f} s of runs, {seconds / 3600:.1f} h one at a time, "
              f"{seconds / 3600 / parallel:.1f} h {parallel} at a time")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pofd", nargs="?")
    p.add_argument("out", nargs="?")
    p.add_argument("--from", dest="source", help="project an earlier calibration's OUT.jsonl")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--parallel", type=int, default=2)
    args = p.parse_args()
    if args.source:
        with open(args.source) as f:
            rows = [json.loads(line) for line in f]
    elif args.pofd and args.out:
        rows = calibrate(args.pofd, args.out, args.steps, tempfile.mkdtemp(prefix="pofd-t1-"))
    else:
        p.error("give POFD OUT.jsonl, or --from OUT.jsonl")
    project(rows, args.seeds, args.parallel)


if __name__ == "__main__":
    main()
