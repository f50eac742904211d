#!/usr/bin/env python3
"""Chaos soak of `pofd up`: a run trained while a driver SIGKILLs its processes, plants a bad
checkpoint in its store and floods its PolicyService, then the same run undisturbed for
comparison. Bounded in time and in kills; it kills only children of the `pofd up` it started,
by PID.

During the disturbed run, every 20-60 s (seeded) the driver SIGKILLs one of: an actor, the
learner, the demo store (at most --kills in all). After the first checkpoint it files a
copy of the run's latest.ckpt in the store under version 10^12 (`pofd checkpoints put`), a
checkpoint stored under a version not its own, which every restarted learner must skip. A
thread calls `pofd policy act` --act-rate times a second. Every 5 s it samples the RSS of
every process of the run.

At the end it checks and prints (JSON in OUT/soak.json, a table on stdout): the run finished
its steps (as many as the undisturbed run); the store's file verifies intact (`pofd demo-store --check`); the store's newest
checkpoint of the run, the planted one aside, is the final policy's version (no acknowledged
write lost); kills by kind and restarts seen by the supervisor; the final evaluation of both
runs (same seed); RSS at start and end per role; the store's size. Exit 1 when a check fails.

Usage: chaos_soak.py POFD OUT [--preset P] [--actors N] [--steps S] [--seed K] [--kills K]
                     [--act-rate R] [--minutes M]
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


def final_eval(pofd, ckpt, episodes=20):
    out = subprocess.run([pofd, "eval", "--checkpoint", ckpt, "--episodes", str(episodes),
                          "--json"], capture_output=True, text=True)
    return json.loads(out.stdout)["mean_return"] if out.returncode == 0 else None


def up(pofd, args, run, out, log):
    cmd = [pofd, "up", "--preset", args.preset, "--actors", str(args.actors),
           "--steps", str(args.steps), "--seed", str(args.seed), "--run", run, "--out", out,
           "--store-listen", "127.0.0.1:0", "--policy-listen", "127.0.0.1:0", "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)


def wait_for(path, seconds):
    deadline = time.time() + seconds
    while time.time() < deadline:
        try:
            with open(path) as f:
                return json.load(f)
        except (OSError, ValueError):
            time.sleep(0.2)
    raise SystemExit(f"soak: {path} did not appear within {seconds} s")


def disturbed(pofd, args, out):
    run = f"soak-{args.seed}"
    run_dir = os.path.join(out, "disturbed")
    log = open(os.path.join(out, "disturbed.log"), "w")
    proc = up(pofd, args, run, run_dir, log)
    ends = wait_for(os.path.join(run_dir, "endpoints.json"), 60)
    rng = random.Random(args.seed)
    kills, rss, acts = [], {}, {"ok": 0, "failed": 0}
    stop = threading.Event()
    deadline = time.time() + 60 * args.minutes

    def sample():
        while not stop.is_set():
            for pid, argv in children(proc.pid) + [(proc.pid, [pofd, "up"])]:
                kib = rss_kib(pid)
                if kib is not None:
                    first_last = rss.setdefault(role(argv), [kib, kib, kib])
                    first_last[1] = kib
                    first_last[2] = max(first_last[2], kib)
            stop.wait(5)

    def flood():
        while not stop.is_set():
            r = subprocess.run([pofd, "policy", "--learner", ends["policy"], "act", "--obs",
                                ",".join(["0"] * args.obs_dim)], capture_output=True)
            acts["ok" if r.returncode == 0 else "failed"] += 1
            stop.wait(1.0 / args.act_rate)

    threads = [threading.Thread(target=sample), threading.Thread(target=flood)]
    for t in threads:
        t.start()
    planted = False
    next_kill = time.time() + rng.uniform(20, 60)
    while proc.poll() is None and time.time() < deadline:
        latest = os.path.join(run_dir, "latest.ckpt")
        if not planted and os.path.exists(latest):
            r = subprocess.run([pofd, "checkpoints", "--store", ends["store"], "--token-file",
                                ends["token"], "put", latest, "--run", run, "--version",
                                str(PLANTED)], capture_output=True, text=True)
            planted = r.returncode == 0
            if not planted:
                print(f"soak: planting failed: {r.stderr.strip()}", flush=True)
        if time.time() >= next_kill and len(kills) < args.kills:
            victims = [(pid, role(argv)) for pid, argv in children(proc.pid)]
            kinds = sorted({"actor" if r.startswith("actor") else r for _, r in victims})
            if kinds:
                kind = rng.choice(kinds)
                pid, name = rng.choice([v for v in victims
                                        if (v[1].startswith("actor") and kind == "actor")
                                        or v[1] == kind])
                os.kill(pid, signal.SIGKILL)
                kills.append({"at_s": round(time.time() - (deadline - 60 * args.minutes), 1),
                              "kind": kind, "role": name, "pid": pid})
                print(f"soak: SIGKILL {name} (pid {pid})", flush=True)
            next_kill = time.time() + rng.uniform(20, 60)
        time.sleep(0.5)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    status = proc.wait()
    stop.set()
    for t in threads:
        t.join()
    log.close()
    return run, run_dir, status, kills, rss, acts, planted


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pofd")
    p.add_argument("out")
    p.add_argument("--preset", default="hopper-sparse")
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--steps", type=int, default=2_000_000)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--kills", type=int, default=12)
    p.add_argument("--act-rate", type=float, default=4.0)
    p.add_argument("--obs-dim", type=int, default=11, help="the env's observation size")
    p.add_argument("--minutes", type=float, default=30.0, help="bound on the disturbed run")
    args = p.parse_args()
    pofd = os.path.abspath(args.pofd)
    os.makedirs(args.out, exist_ok=True)
    started = time.time()
    run, run_dir, status, kills, rss, acts, planted = disturbed(pofd, args, args.out)
    disturbed_s = time.time() - started

    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f if line.strip()]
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

    calm_dir = os.path.join(args.out, "undisturbed")
    calm_started = time.time()
    with open(os.path.join(args.out, "undisturbed.log"), "w") as log:
        calm_status = up(pofd, args, f"calm-{args.seed}", calm_dir, log).wait()
    calm_s = time.time() - calm_started
    with open(os.path.join(calm_dir, "metrics.jsonl")) as f:
        calm_rows = [json.loads(line) for line in f if line.strip()]
    calm_steps = calm_rows[-1]["env_steps"] if calm_rows else 0

    result = {
        "preset": args.preset, "actors": args.actors, "steps": args.steps, "seed": args.seed,
        "disturbed": {
            "exit": status, "wall_s": round(disturbed_s, 1), "env_steps": steps,
            "kills": kills, "kills_by_kind": {k: sum(1 for x in kills if x["kind"] == k)
                                              for k in sorted({x["kind"] for x in kills})},
            "restarts_seen": restarts, "planted_checkpoint": planted,
            "planted_skipped_by_learners": skipped, "act_calls": acts,
            "store_check": (check.stdout + check.stderr).strip(),
            "store_versions": versions, "final_policy_version": final_version,
            "store_bytes": store_bytes,
            "rss_kib_first_last_peak": rss,
            "final_eval_20": final_eval(pofd, os.path.join(run_dir, "final.ckpt")),
        },
        "undisturbed": {
            "exit": calm_status, "wall_s": round(calm_s, 1), "env_steps": calm_steps,
            "final_eval_20": final_eval(pofd, os.path.join(calm_dir, "final.ckpt")),
        },
    }
    failures = []
    if status != 0:
        failures.append(f"the disturbed run exited {status}")
    if steps != calm_steps:
        failures.append(f"the disturbed run stopped at {steps} steps, the undisturbed one at "
                        f"{calm_steps}")
    if check.returncode != 0:
        failures.append("the store's file is damaged")
    if newest_real != final_version:
        failures.append(f"the store's newest checkpoint is {newest_real}, the final policy "
                        f"{final_version}")
    result["failures"] = failures
    with open(os.path.join(args.out, "soak.json"), "w") as f:
        json.dump(result, f, indent=2)
    d, u = result["disturbed"], result["undisturbed"]
    print(f"soak: {args.preset}, {args.actors} actors, {args.steps} steps, seed {args.seed}")
    print(f"  disturbed:   exit {d['exit']}, {d['wall_s']} s, {d['env_steps']} steps, "
          f"final eval {d['final_eval_20']}")
    print(f"  undisturbed: exit {u['exit']}, {u['wall_s']} s, final eval {u['final_eval_20']}")
    print(f"  kills {d['kills_by_kind']}, restarts seen {d['restarts_seen']}, planted "
          f"{d['planted_checkpoint']} (skipped {d['planted_skipped_by_learners']} times), "
          f"Act {d['act_calls']}")
    print(f"  store: {d['store_check']}; {d['store_bytes']} bytes; versions {d['store_versions']}")
    for r, (first, last, peak) in sorted(d["rss_kib_first_last_peak"].items()):
        print(f"  RSS {r:<12} first {first / 1024:7.1f} MiB  last {last / 1024:7.1f} MiB  "
              f"peak {peak / 1024:7.1f} MiB")
    for f in failures:
        print(f"  FAILED: {f}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
