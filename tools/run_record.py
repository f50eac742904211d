"""One raw-result line for docs/results/*.jsonl: a finished `pofd train` directory and its
`pofd eval --json` output, as the tables in docs/ are made from.

    python3 tools/run_record.py --run DIR --eval EVAL.json --command "pofd train ..." \
        --field preset=hopper-sparse --field algo=ddpgfd --field seed=0 >> docs/results/X.jsonl

The line holds the given fields, the env steps trained, the training seconds (the sum of the
metrics rows' rollout_s and update_s, which is what the run's closing line prints), the
chunks dropped as stale, the command, the whole evaluation (every episode's return) and the
curve of the metrics rows' mean training return (from the first row with a finished
episode), thinned to at most 200 points.
"""

import argparse
import json
import os


def value(text):
    """A field's value: a number when it reads as one."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="the training directory")
    parser.add_argument("--eval", required=True, help="its `pofd eval --json` output")
    parser.add_argument("--command", required=True)
    parser.add_argument("--field", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    record = {}
    for field in args.field:
        key, sep, text = field.partition("=")
        if not sep:
            parser.error(f"--field {field}: expected KEY=VALUE")
        record[key] = value(text)
    with open(os.path.join(args.run, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    if not rows:
        parser.error(f"{args.run}/metrics.jsonl has no rows")
    record["env_steps"] = rows[-1]["env_steps"]
    record["training_seconds"] = round(sum(r["rollout_s"] + r["update_s"] for r in rows), 1)
    record["dropped_chunks"] = sum(r["dropped_chunks"] for r in rows)
    record["command"] = args.command
    with open(args.eval) as f:
        record["evaluation"] = json.load(f)
    # Rows before the first finished episode have no mean return.
    scored = [r for r in rows if r["mean_return"] is not None]
    stride = max(1, -(-len(scored) // 200))
    record["curve"] = [
        [r["env_steps"], round(r["mean_return"], 2)] for r in scored[::stride]
    ]
    print(json.dumps(record))


if __name__ == "__main__":
    main()
