#!/usr/bin/env python3
"""`pofd up --actors N` against `pofd train` on the same presets and seeds: final returns
and trained env steps/s, one run at a time, the two kinds interleaved seed by seed.

For each preset and each seed, in turn: `pofd train --preset P --seed K`, then `pofd up
--preset P --actors N --seed K` (the preset's own budget unless --steps), each final policy
evaluated deterministically (`pofd eval --episodes E`). Each run's trained env steps and
seconds are what its closing line says ("trained S env steps in T s"), its stale share what
the learner's says. Writes one JSON object per run to OUT (raw results, to rebuild the
table from) and prints per preset: each run, the medians, up's env steps/s over train's,
and whether up's mean final return lies inside the spread (lowest-highest) of train's.

Usage: up_vs_train.py POFD OUT.jsonl --presets P,P --seeds K,K,K [--actors N]
                      [--steps S] [--episodes E] [--work DIR]
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

TRAINED = re.compile(r"trained (\d+) env steps in ([\d.]+) s")
INTAKE = re.compile(r"chunks accepted (\d+), stale (\d+) \(([\d.]+)% of the steps")


def run(cmd):
    started = time.time()
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stderr[-2000:]}")
    return out.stderr, time.time() - started


def evaluate(pofd, ckpt, episodes):
    out = subprocess.run([pofd, "eval", "--checkpoint", ckpt, "--episodes", str(episodes),
                          "--json", "--quiet"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)["mean_return"]


def one(pofd, args, kind, preset, seed, work):
    out = os.path.join(work, f"{preset}-{kind}-{seed}")
    cmd = [pofd, kind, "--preset", preset, "--seed", str(seed), "--out", out]
    if kind == "up":
        cmd += ["--actors", str(args.actors), "--run", f"{preset}-up-{seed}",
                "--store-listen", "127.0.0.1:0", "--policy-listen", "127.0.0.1:0"]
    if args.steps:
        cmd += ["--steps", str(args.steps)]
    said, wall = run(cmd)
    trained = TRAINED.findall(said)
    if not trained:
        sys.exit(f"{' '.join(cmd)}: no 'trained ... env steps in ... s' line:\n{said[-2000:]}")
    steps, seconds = int(trained[-1][0]), float(trained[-1][1])
    intake = INTAKE.findall(said)
    row = {"preset": preset, "kind": kind, "seed": seed, "actors": args.actors if kind == "up"
           else None, "env_steps": steps, "seconds": seconds, "wall_s": round(wall, 1),
           "env_steps_per_s": steps / seconds,
           "final_eval": evaluate(pofd, os.path.join(out, "final.ckpt"), args.episodes),
           "episodes": args.episodes, "command": " ".join(cmd[1:])}
    if intake:
        accepted, stale, share = intake[-1]
        row.update(chunks_accepted=int(accepted), chunks_stale=int(stale),
                   stale_percent_of_steps=float(share))
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pofd")
    p.add_argument("out")
    p.add_argument("--presets", required=True)
    p.add_argument("--seeds", required=True)
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--work", default=None, help="where the run directories go (a temp dir)")
    args = p.parse_args()
    pofd = os.path.abspath(args.pofd)
    work = args.work or tempfile.mkdtemp(prefix="pofd-up-vs-train-")
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    with open(args.out, "w") as f:
        for preset in args.presets.split(","):
            for seed in seeds:
                for kind in ("train", "up"):
                    row = one(pofd, args, kind, preset, seed, work)
                    rows.append(row)
                    f.write(json.dumps(row) + "\n")
                    f.flush()
                    print(f"{preset} {kind} seed {seed}: final {row['final_eval']:.1f}, "
                          f"{row['env_steps_per_s']:,.0f} env steps/s", file=sys.stderr)
    for preset in args.presets.split(","):
        mine = [r for r in rows if r["preset"] == preset]
        print(f"\n{preset} ({args.episodes}-episode final evaluations; `pofd up` with "
              f"{args.actors} actors)")
        print(f"{'run':<8} {'seed':>5} {'final return':>13} {'env steps/s':>12} {'stale':>10}")
        for r in mine:
            stale = (f"{r['stale_percent_of_steps']:.1f}%" if "stale_percent_of_steps" in r
                     else "-")
            print(f"{r['kind']:<8} {r['seed']:>5} {r['final_eval']:>13.1f} "
                  f"{r['env_steps_per_s']:>12,.0f} {stale:>10}")
        train = [r for r in mine if r["kind"] == "train"]
        up = [r for r in mine if r["kind"] == "up"]
        lo, hi = min(r["final_eval"] for r in train), max(r["final_eval"] for r in train)
        up_mean = statistics.mean(r["final_eval"] for r in up)
        speed = (statistics.median(r["env_steps_per_s"] for r in up)
                 / statistics.median(r["env_steps_per_s"] for r in train))
        verdict = "inside" if lo <= up_mean <= hi else ("above" if up_mean > hi else "below")
        print(f"up's mean final return {up_mean:.1f}, {verdict} train's spread "
              f"{lo:.1f}-{hi:.1f} (train's mean "
              f"{statistics.mean(r['final_eval'] for r in train):.1f}); up's median env "
              f"steps/s {speed:.2f}x train's")


if __name__ == "__main__":
    main()
