#!/usr/bin/env python3
"""Chaos soak of `pofd up`: a run trained while a driver SIGKILLs its processes, plants a bad
checkpoint in its store and floods its PolicyService, beside undisturbed runs of the same
preset (the disturbed run's seed and others: the seed spread it is judged against), all
started together so that they share the machine alike. Bounded in time and in kills; it kills
only children of the `pofd up` it started, by PID.

During the disturbed run's first --minutes, every 20-60 s (seeded) the driver SIGKILLs one
of: an actor, the learner, the demo store (at most --kills in all; --kill-kinds narrows the
choice, to find which kind of fault costs what); then the run finishes
its steps undisturbed. After the first checkpoint it files a
copy of the run's latest.ckpt in the store under version 10^12 (`pofd checkpoints put`), a
checkpoint stored under a version not its own, which every restarted learner must skip. A
thread calls `pofd policy act` --act-rate times a second while the run trains. Every 5 s it
samples the RSS of every process of every run.

At the end it checks and prints (JSON in OUT/soak.json, a table on stdout): the run finished
its steps (as many as the undisturbed runs); the store's file verifies intact (`pofd
demo-store --check`); the store's newest checkpoint of the run, the planted one aside, is the
final policy's version (no acknowledged write lost); the disturbed run's final evaluation is
not below the lowest of the undisturbed runs', nor the mean of its training curve (mean
return of the recent episodes at CURVE_POINTS evenly spaced env steps) below theirs (the
points inside, above and below their range are printed); every process of every run that
lived RSS_MIN_LIFE_S or more stayed flat (see RSS_GROWTH). Also printed: kills by kind,
restarts seen by the supervisor, Act calls answered, the store's size, and the env steps lost
to learner kills (trained by a killed learner since its last checkpoint, so trained again:
the steps `pofd policy info` reported just before each kill against its successor's first
report). Exit 1 when a check
fails.

Usage: chaos_soak.py POFD OUT [--preset P] [--actors N] [--steps S] [--seed K]
                     [--calm-seeds K,K,...] [--kills K] [--act-rate R] [--minutes M]
                     [--episodes E] [--kill-kinds actor,learner,demo-store]
"""

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time

PLANTED = 10**12
CURVE_POINTS = 20
# A process is flat when its RSS at its last sample is within RSS_GROWTH x + RSS_SLACK_MIB of
# its RSS once settled (RSS_SETTLE_S after it was first seen: buffers, the allocator's pools
# and the first checkpoints take their size in the first minutes). Judged on the processes
# that lived RSS_MIN_LIFE_S or more; a killed and restarted one is a new process.
RSS_SETTLE_S = 120
RSS_MIN_LIFE_S = 600
RSS_GROWTH = 1.25
RSS_SLACK_MIB = 4


def children(pid):
    """(pid, argv) of the processes whose parent is pid."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
            out.append((int(entry), [a.decode() for a in argv if a]))
        except (OSError, IndexError, ValueError):
            pass
    return out


def role(argv):
    if len(argv) < 2:
        return "?"
    if argv[1] == "actor":
        return "actor " + argv[argv.index("--actor-id") + 1]
    return argv[1]


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def final_eval(pofd, ckpt, episodes):
    out = subprocess.run([pofd, "eval", "--checkpoint", ckpt, "--episodes", str(episodes),
                          "--json", "--quiet"], capture_output=True, text=True)
    return json.loads(out.stdout)["mean_return"] if out.returncode == 0 else None


def metrics(run_dir):
    try:
        with open(os.path.join(run_dir, "metrics.jsonl")) as f:
            return [json.loads(line) for line in f if line.strip()]
    except OSError:
        return []


def curve(rows, steps):
    """The mean recent return at CURVE_POINTS evenly spaced env steps (the last row at or
    before each; a resumed learner's rows repeat steps, the later row wins)."""
    points = []
    for k in range(1, CURVE_POINTS + 1):
        at = steps * k // CURVE_POINTS
        before = [r for r in rows if r["env_steps"] <= at and r.get("mean_return") is not None]
        points.append(before[-1]["mean_return"] if before else None)
    return points


def up(pofd, args, run, out, log, seed):
    cmd = [pofd, "up", "--preset", args.preset, "--actors", str(args.actors),
           "--steps", str(args.steps), "--seed", str(seed), "--run", run, "--out", out,
           "--store-listen", "127.0.0.1:0", "--policy-listen", "127.0.0.1:0", "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)


def trained_steps(pofd, policy):
    """The env steps the live learner reports (`pofd policy info`), None while none answers."""
    r = subprocess.run([pofd, "policy", "--learner", policy, "--json", "info"],
                       capture_output=True, text=True)
    try:
        return json.loads(r.stdout)["env_steps"] if r.returncode == 0 else None
    except (ValueError, KeyError):
        return None


def wait_for(path, seconds):
    deadline = time.time() + seconds
    while time.time() < deadline:
        try:
            with open(path) as f:
                return json.load(f)
        except (OSError, ValueError):
            time.sleep(0.2)
    raise SystemExit(f"soak: {path} did not appear within {seconds} s")


def disturbed(pofd, args, out, calm):
    run = f"soak-{args.seed}"
    run_dir = os.path.join(out, "disturbed")
    log = open(os.path.join(out, "disturbed.log"), "w")
    proc = up(pofd, args, run, run_dir, log, seed=args.seed)
    ends = wait_for(os.path.join(run_dir, "endpoints.json"), 60)
    rng = random.Random(args.seed)
    kills, rss, acts = [], {}, {"ok": 0, "failed": 0}
    stop = threading.Event()
    deadline = time.time() + 60 * args.minutes

    def sample():
        runs = [("disturbed", proc)] + [(f"undisturbed-{seed}", p) for seed, p in calm]
        while not stop.is_set():
            now = time.time()
            for name, up_proc in runs:
                for pid, argv in children(up_proc.pid) + [(up_proc.pid, [pofd, "up"])]:
                    kib = rss_kib(pid)
                    if kib is None:
                        continue
                    r = rss.setdefault(pid, {"run": name, "role": role(argv), "seen_s": now,
                                             "first": kib, "settled": None, "last": kib,
                                             "last_s": now, "peak": kib})
                    if r["settled"] is None and now - r["seen_s"] >= RSS_SETTLE_S:
                        r["settled"] = kib
                    r["last"], r["last_s"], r["peak"] = kib, now, max(r["peak"], kib)
            stop.wait(5)

    def flood():
        while not stop.is_set() and proc.poll() is None:
            r = subprocess.run([pofd, "policy", "--learner", ends["policy"], "act", "--obs",
                                ",".join(["0"] * args.obs_dim)], capture_output=True)
            acts["ok" if r.returncode == 0 else "failed"] += 1
            stop.wait(1.0 / args.act_rate)

    threads = [threading.Thread(target=sample), threading.Thread(target=flood)]
    for t in threads:
        t.start()
    planted = False
    next_kill = time.time() + rng.uniform(20, 60)
    resuming = None  # the last learner kill, until its successor answers
    while proc.poll() is None:
        if resuming is not None:
            now = trained_steps(pofd, ends["policy"])
            if now is not None:
                resuming["resumed_env_steps"] = now
                resuming = None
        latest = os.path.join(run_dir, "latest.ckpt")
        if not planted and os.path.exists(latest):
            r = subprocess.run([pofd, "checkpoints", "--store", ends["store"], "--token-file",
                                ends["token"], "put", latest, "--run", run, "--version",
                                str(PLANTED)], capture_output=True, text=True)
            planted = r.returncode == 0
            if not planted:
                print(f"soak: planting failed: {r.stderr.strip()}", flush=True)
        if time.time() >= next_kill and time.time() < deadline and len(kills) < args.kills:
            victims = [(pid, role(argv)) for pid, argv in children(proc.pid)]
            kinds = sorted({"actor" if r.startswith("actor") else r for _, r in victims}
                           & set(args.kill_kinds.split(",")))
            if kinds:
                kind = rng.choice(kinds)
                pid, name = rng.choice([v for v in victims
                                        if (v[1].startswith("actor") and kind == "actor")
                                        or v[1] == kind])
                # A learner's steps since its last checkpoint are trained again by its
                # successor: the steps it reported just before the kill, against those its
                # successor first reports (at most one iteration past where it resumed).
                before = trained_steps(pofd, ends["policy"]) if kind == "learner" else None
                os.kill(pid, signal.SIGKILL)
                kills.append({"at_s": round(time.time() - (deadline - 60 * args.minutes), 1),
                              "kind": kind, "role": name, "pid": pid})
                if kind == "learner":
                    kills[-1].update(env_steps_before=before, resumed_env_steps=None)
                    resuming = kills[-1]
                print(f"soak: SIGKILL {name} (pid {pid})", flush=True)
            next_kill = time.time() + rng.uniform(20, 60)
        time.sleep(0.5)
    status = proc.wait()
    ended = time.time()
    for _, p in calm:
        p.wait()
    stop.set()
    for t in threads:
        t.join()
    log.close()
    return run, run_dir, status, ended, kills, rss, acts, planted


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pofd")
    p.add_argument("out")
    p.add_argument("--preset", default="hopper-sparse")
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--steps", type=int, default=4_000_000)
    p.add_argument("--seed", type=int, default=100, help="the disturbed run's seed")
    p.add_argument("--calm-seeds", default="100,101,102",
                   help="seeds of the undisturbed runs, started beside the disturbed one")
    p.add_argument("--kills", type=int, default=40)
    p.add_argument("--act-rate", type=float, default=4.0)
    p.add_argument("--obs-dim", type=int, default=11, help="the env's observation size")
    p.add_argument("--minutes", type=float, default=30.0,
                   help="how long the driver disturbs the run")
    p.add_argument("--episodes", type=int, default=100, help="episodes of each final evaluation")
    p.add_argument("--kill-kinds", default="actor,learner,demo-store",
                   help="the kinds of process the driver may kill")
    args = p.parse_args()
    pofd = os.path.abspath(args.pofd)
    os.makedirs(args.out, exist_ok=True)
    calm_seeds = [int(x) for x in args.calm_seeds.split(",")]
    started = time.time()
    calm = []
    for seed in calm_seeds:
        run_dir = os.path.join(args.out, f"undisturbed-{seed}")
        log = open(os.path.join(args.out, f"undisturbed-{seed}.log"), "w")
        calm.append((seed, run_dir, log, up(pofd, args, f"calm-{seed}", run_dir, log,
                                             seed=seed)))
    run, run_dir, status, ended, kills, rss, acts, planted = disturbed(
        pofd, args, args.out, [(seed, proc) for seed, _, _, proc in calm])
    disturbed_s = ended - started
    calm_status = {seed: proc.wait() for seed, _, _, proc in calm}
    calm_s = time.time() - started
    for _, _, log, _ in calm:
        log.close()

    rows = metrics(run_dir)
    steps = rows[-1]["env_steps"] if rows else 0
    final_version = rows[-1]["policy_version"] if rows else None
    with open(os.path.join(args.out, "disturbed.log")) as f:
        said = f.read().splitlines()
    restarts = sum(1 for line in said if "exited" in line and "restart" in line)
    skipped = sum(1 for line in said if f"skipping checkpoint version {PLANTED}" in line)
    check = subprocess.run([pofd, "demo-store", "--data", os.path.join(run_dir, "store"),
                            "--check"], capture_output=True, text=True)
    # The store's checkpoints of the run, read back through a store of its own.
    store = subprocess.Popen([pofd, "demo-store", "--listen", "127.0.0.1:0", "--data",
                              os.path.join(run_dir, "store")], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    url = next(w for w in store.stdout.readline().split() if w.startswith("http")).rstrip(",")
    listed = subprocess.run([pofd, "checkpoints", "--store", url, "--json", "ls", "--run", run],
                            capture_output=True, text=True)
    store.send_signal(signal.SIGTERM)
    store.wait()
    versions = [c["version"] for c in json.loads(listed.stdout or "[]")]
    newest_real = max((v for v in versions if v != PLANTED), default=None)
    store_bytes = os.path.getsize(os.path.join(run_dir, "store", "store.redb"))

    undisturbed = {}
    for seed, calm_dir, _, _ in calm:
        calm_rows = metrics(calm_dir)
        with open(os.path.join(args.out, f"undisturbed-{seed}.log")) as f:
            calm_said = f.read().splitlines()
        undisturbed[seed] = {
            "exit": calm_status[seed],
            "env_steps": calm_rows[-1]["env_steps"] if calm_rows else 0,
            "restarts_seen": sum(1 for line in calm_said if "exited" in line and "restart" in line),
            "final_eval": final_eval(pofd, os.path.join(calm_dir, "final.ckpt"), args.episodes),
            "curve": curve(calm_rows, args.steps),
        }
    own_curve = curve(rows, args.steps)
    inside, above, below = 0, 0, 0
    for k, value in enumerate(own_curve):
        others = [u["curve"][k] for u in undisturbed.values() if u["curve"][k] is not None]
        if value is None or not others:
            below += 1
        elif value < min(others):
            below += 1
        elif value > max(others):
            above += 1
        else:
            inside += 1

    measured = [k for k in kills if k.get("env_steps_before") is not None
                and k.get("resumed_env_steps") is not None]
    lost = sum(max(0, k["env_steps_before"] - k["resumed_env_steps"]) for k in measured)

    def area(points):
        return sum(p or 0.0 for p in points) / len(points)
    calm_areas = [area(u["curve"]) for u in undisturbed.values()]
    result = {
        "preset": args.preset, "actors": args.actors, "steps": args.steps, "seed": args.seed,
        "minutes_disturbed": args.minutes, "kill_kinds": args.kill_kinds.split(","),
        "curve_points": CURVE_POINTS,
        "disturbed": {
            "exit": status, "wall_s": round(disturbed_s, 1), "env_steps": steps,
            "kills": kills, "kills_by_kind": {k: sum(1 for x in kills if x["kind"] == k)
                                              for k in sorted({x["kind"] for x in kills})},
            "steps_lost_to_learner_kills": lost, "learner_kills_measured": len(measured),
            "restarts_seen": restarts, "planted_checkpoint": planted,
            "planted_skipped_by_learners": skipped, "act_calls": acts,
            "store_check": (check.stdout + check.stderr).strip(),
            "store_versions": versions, "final_policy_version": final_version,
            "store_bytes": store_bytes,
            "rss_kib_per_process": sorted(rss.values(), key=lambda r: (r["run"], r["seen_s"])),
            "final_eval": final_eval(pofd, os.path.join(run_dir, "final.ckpt"), args.episodes),
            "curve": own_curve, "curve_points_inside_above_below": [inside, above, below],
            "curve_mean": area(own_curve),
        },
        "undisturbed": undisturbed, "undisturbed_wall_s_all": round(calm_s, 1),
        "undisturbed_curve_means": calm_areas,
        "final_eval_episodes": args.episodes,
    }
    d = result["disturbed"]
    failures = []
    if status != 0:
        failures.append(f"the disturbed run exited {status}")
    for seed, u in undisturbed.items():
        if u["exit"] != 0:
            failures.append(f"the undisturbed run of seed {seed} exited {u['exit']}")
        if steps != u["env_steps"]:
            failures.append(f"the disturbed run stopped at {steps} steps, the undisturbed one "
                            f"of seed {seed} at {u['env_steps']}")
    if check.returncode != 0:
        failures.append("the store's file is damaged")
    if newest_real != final_version:
        failures.append(f"the store's newest checkpoint is {newest_real}, the final policy "
                        f"{final_version}")
    finals = [u["final_eval"] for u in undisturbed.values() if u["final_eval"] is not None]
    if d["final_eval"] is None or not finals or d["final_eval"] < min(finals):
        failures.append(f"the disturbed run's final evaluation {d['final_eval']} is below the "
                        f"undisturbed runs' {finals}")
    if area(own_curve) < min(calm_areas):
        failures.append(f"the disturbed curve's mean {area(own_curve):.1f} is below the "
                        f"undisturbed runs' {[round(a, 1) for a in calm_areas]}")
    judged = [r for r in rss.values()
              if r["settled"] is not None and r["last_s"] - r["seen_s"] >= RSS_MIN_LIFE_S]
    for r in judged:
        if r["last"] > RSS_GROWTH * r["settled"] + RSS_SLACK_MIB * 1024:
            failures.append(f"RSS of {r['run']} {r['role']} grew from {r['settled'] / 1024:.1f} "
                            f"to {r['last'] / 1024:.1f} MiB")
    result["rss_judged_processes"] = len(judged)
    result["failures"] = failures
    with open(os.path.join(args.out, "soak.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(f"soak: {args.preset}, {args.actors} actors, {args.steps} steps, disturbed seed "
          f"{args.seed} for {args.minutes} min, undisturbed seeds {calm_seeds}")
    print(f"  disturbed:   exit {d['exit']}, {d['wall_s']} s, {d['env_steps']} steps, "
          f"final eval {d['final_eval']} ({args.episodes} episodes)")
    for seed, u in undisturbed.items():
        print(f"  undisturbed {seed}: exit {u['exit']}, {u['env_steps']} steps, restarts "
              f"{u['restarts_seen']}, final eval {u['final_eval']}")
    print(f"  curve: mean over {CURVE_POINTS} points {area(own_curve):.1f}, undisturbed "
          f"{[round(a, 1) for a in calm_areas]}; inside their range at {inside} points, above "
          f"{above}, below {below}")
    print(f"  kills {d['kills_by_kind']}, restarts seen {d['restarts_seen']}, planted "
          f"{d['planted_checkpoint']} (skipped {d['planted_skipped_by_learners']} times), "
          f"Act {d['act_calls']}")
    print(f"  steps trained again after learner kills: {d['steps_lost_to_learner_kills']} over "
          f"the {d['learner_kills_measured']} kills whose before and after were both read")
    print(f"  store: {d['store_check']}; {d['store_bytes']} bytes; versions {d['store_versions']}")
    print(f"  RSS of the {len(judged)} processes that lived {RSS_MIN_LIFE_S} s or more "
          f"(settled at {RSS_SETTLE_S} s / last / peak, MiB):")
    for r in sorted(judged, key=lambda r: (r["run"], r["role"])):
        print(f"    {r['run']:<16} {r['role']:<12} {r['settled'] / 1024:7.1f} "
              f"{r['last'] / 1024:7.1f} {r['peak'] / 1024:7.1f}  "
              f"({(r['last_s'] - r['seen_s']) / 60:.0f} min)")
    for f in failures:
        print(f"  FAILED: {f}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
