"""Records conformance files in the layout of actor/tests/conformance (gzipped JSON), with other seeds.

Needs Python 3.10 with mujoco==2.2.2, gymnasium==0.29.1, numpy and imageio (the versions the
reference was recorded with). The model section of each file is copied from the reference
file of the same env (same models); the cases are recorded anew:

    python tools/record_conformance.py --seeds 100 101 102 --out /tmp/conf
    POFD_CONFORMANCE_DIR=/tmp/conf cargo nextest run -E 'test(replays_every)'
"""

import argparse
import gzip
import json
import math
import pathlib

import gymnasium as gym
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "actor" / "tests" / "conformance"


def f(x):
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if math.isnan(x):
        return "nan"
    return x


def fl(a):
    return [f(x) for x in np.asarray(a, dtype=np.float64).ravel()]


def sim_state(u, record):
    if hasattr(u, "data"):
        record.update(qpos=fl(u.data.qpos), qvel=fl(u.data.qvel),
                      qacc_warmstart=fl(u.data.qacc_warmstart), time=f(u.data.time))
    else:
        record["state"] = fl(u.state)
    return record


def record_case(env_id, seed, scale, keep_going, max_steps):
    env = gym.make(env_id)
    u = env.unwrapped
    handed = {}
    if hasattr(u, "set_state"):
        original = u.set_state

        def capture(qpos, qvel):
            handed["qpos_set"], handed["qvel_set"] = fl(qpos), fl(qvel)
            original(qpos, qvel)

        u.set_state = capture
    obs, info = env.reset(seed=seed)
    reset = sim_state(u, {"obs": fl(obs), "info": {}})
    reset.update(handed)
    rng = np.random.default_rng(seed)
    space = env.action_space
    steps, ended_by, ever_terminated = [], "limit", False
    for t in range(max_steps):
        if isinstance(space, gym.spaces.Discrete):
            action = int(rng.integers(0, space.n))
        else:
            mid, half = (space.high + space.low) / 2, (space.high - space.low) / 2
            a = rng.uniform(mid - scale * half, mid + scale * half).astype(np.float32)
            action = a.astype(np.float64)
        obs, reward, terminated, truncated, info = env.step(action)
        steps.append(sim_state(u, {
            "t": t, "action": action if isinstance(action, int) else fl(action),
            "obs": fl(obs), "reward": f(reward), "terminated": bool(terminated),
            "truncated": bool(truncated), "info": {k: f(v) for k, v in info.items()},
        }))
        ever_terminated |= bool(terminated)
        if truncated:
            ended_by = "truncated"
            break
        if terminated and not keep_going:
            ended_by = "terminated"
            break
    return {"seed": seed, "action_scale": scale, "continue_after_terminated": keep_going,
            "reset": reset, "steps": steps, "num_steps": len(steps), "ended_by": ended_by,
            "ever_terminated": ever_terminated}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--max-steps", type=int, default=200)
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for ref in sorted(REFERENCE.glob("*.json.gz")):
        head = json.loads(gzip.decompress(ref.read_bytes()))
        env_id = head["env_id"]
        mujoco = "mujoco" in head
        cases = [record_case(env_id, s, 1.0, False, args.max_steps) for s in args.seeds]
        if mujoco:
            cases.append(record_case(env_id, args.seeds[0] + 1, 1.5, False, args.max_steps))
            cases.append(record_case(env_id, args.seeds[0] + 2, 1.0, True, args.max_steps))
        head["cases"] = cases
        (args.out / ref.name).write_bytes(gzip.compress(json.dumps(head).encode(), 9))
        print(env_id, sum(c["num_steps"] for c in cases), "steps")


if __name__ == "__main__":
    main()
