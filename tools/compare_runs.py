"""Whether two run directories trained the same run: metrics.jsonl row for row, every field
but the wall-clock ones (fields renamed since are compared under today's name), and (when
both have one) the same eval.json.

    pofd train --preset hopper-sparse --steps 20480 --seed 0 --out A --quiet
    pofd eval --checkpoint A/final.ckpt --episodes 20 --json > A/eval.json
    (the same with another binary into B)
    python3 tools/compare_runs.py A B

Exit 0 when they are the same, 1 with the first difference otherwise.
"""

import json
import pathlib
import sys

WALL_CLOCK = {"steps_per_s", "rollout_s", "update_s"}
# Fields renamed since: older files' name -> today's.
RENAMED = {"ent_coef": "lambda2"}


def rows(run):
    with open(run / "metrics.jsonl") as f:
        return [
            {RENAMED.get(k, k): v for k, v in json.loads(line).items() if k not in WALL_CLOCK}
            for line in f
        ]


def main():
    a, b = (pathlib.Path(p) for p in sys.argv[1:3])
    ra, rb = rows(a), rows(b)
    if len(ra) != len(rb):
        print(f"{len(ra)} rows against {len(rb)}")
        return 1
    for i, (x, y) in enumerate(zip(ra, rb), start=1):
        if x != y:
            diff = {k: (x.get(k), y.get(k)) for k in x.keys() | y.keys() if x.get(k) != y.get(k)}
            print(f"row {i} differs: {diff}")
            return 1
    evals = [p / "eval.json" for p in (a, b)]
    if all(e.exists() for e in evals):
        ea, eb = (json.loads(e.read_text()) for e in evals)
        if ea != eb:
            print(f"evaluations differ: {ea} against {eb}")
            return 1
    print(f"same run: {len(ra)} rows equal but for wall-clock fields; evaluations equal")
    return 0


if __name__ == "__main__":
    sys.exit(main())
