#!/usr/bin/env python3
"""Debian's libmujoco 2.2.2 against the PyPI wheel's, per env, interleaved over rounds.

A process loads one MuJoCo library, so the two cannot share a run of `pofd bench envs`:
this driver alternates whole runs (Debian, wheel, Debian, wheel, ...; `--rounds` of each,
one timed run per env each time), checks from each run's own report which library it ran
on, and prints per env the median env steps/s on each library (lowest-highest), and the
median and spread of the wheel-to-Debian ratio taken round by round.

Each run is pointed at its library by LD_LIBRARY_PATH, which the loader reads before the
binary's own run path (a `pofd` built on the wheel names the wheel's directory there).

Usage: compare_mujoco.py POFD WHEEL_LIB_DIR [--debian-lib-dir DIR] [--rounds N] [--env ENV ...]
  WHEEL_LIB_DIR: the lib/ folder `scripts/setup.sh` unpacked
  (default ~/.local/share/pofd/mujoco-2.2.2-wheel/lib); --debian-lib-dir: where Debian's
  libmujoco-dev put libmujoco.so.2.2.2 (default /usr/lib/x86_64-linux-gnu).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys


def bench(pofd, lib_dir, envs):
    env = dict(os.environ, LD_LIBRARY_PATH=lib_dir)
    cmd = [pofd, "bench", "envs", "--json", "--rounds", "1"]
    for e in envs:
        cmd += ["--env", e]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    for row in rows:
        if not row["mujoco"].split(", ", 1)[1].startswith(lib_dir):
            sys.exit(f"a run meant for {lib_dir} ran on {row['mujoco']}")
    return rows


def spread(xs, fmt):
    return f"{fmt(statistics.median(xs))} ({fmt(min(xs))}-{fmt(max(xs))})"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("pofd")
    default = os.path.expanduser("~/.local/share/pofd/mujoco-2.2.2-wheel/lib")
    parser.add_argument("wheel_lib_dir", nargs="?", default=default)
    parser.add_argument("--debian-lib-dir", default="/usr/lib/x86_64-linux-gnu")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--env", action="append", default=[])
    args = parser.parse_args()
    wheel_dir = os.path.abspath(args.wheel_lib_dir)
    if not os.path.exists(os.path.join(wheel_dir, "libmujoco.so.2.2.2")):
        sys.exit(f"{wheel_dir} holds no libmujoco.so.2.2.2: run scripts/setup.sh")
    debian_dir = os.path.abspath(args.debian_lib_dir)
    if not os.path.exists(os.path.join(debian_dir, "libmujoco.so.2.2.2")):
        sys.exit(f"{debian_dir} holds no libmujoco.so.2.2.2: install Debian's libmujoco-dev")
    runs = {"debian": [], "wheel": []}
    libraries = {}
    for r in range(args.rounds):
        for side, lib in (("debian", debian_dir), ("wheel", wheel_dir)):
            rows = bench(args.pofd, lib, args.env)
            libraries[side] = rows[0]["mujoco"]
            runs[side].append({row["env"]: row for row in rows})
            print(f"round {r + 1} of {args.rounds}: {side} done", file=sys.stderr)
    print(f"debian: {libraries['debian']}")
    print(f"wheel:  {libraries['wheel']}")
    print(f"{args.rounds} rounds, each one `pofd bench envs --rounds 1` per library in turn; "
          "env steps/s median (lowest-highest), ratio wheel/debian round by round")
    print(f"{'env':<27} {'debian env steps/s':>26} {'wheel env steps/s':>26} {'wheel/debian':>22}")
    for env in runs["debian"][0]:
        deb = [run[env]["env_steps_per_s"] for run in runs["debian"]]
        whl = [run[env]["env_steps_per_s"] for run in runs["wheel"]]
        ratios = [w / d for w, d in zip(whl, deb)]
        print(f"{env:<27} {spread(deb, lambda x: f'{x:,.0f}'):>26} "
              f"{spread(whl, lambda x: f'{x:,.0f}'):>26} {spread(ratios, lambda x: f'{x:.3f}'):>22}")


if __name__ == "__main__":
    main()
