#!/usr/bin/env python3
"""How many held-out poses several evaluations capture together: for each k, the poses that
exactly k of them capture, and the poses captured by at least one, by a majority and by all.
The files must come from the same `capture evaluate --scenarios … --episodes … --seed …`.

    scripts/pose-overlap.py docs/training/imitate/twist-dart/seed0-evaluation.json \\
        docs/training/imitate/twist-dart/seed2-evaluation.json [...]
"""
import collections
import json
import sys


def outcomes(path):
    episodes = json.load(open(path))["episodes"]
    return {(e["scenario"], e["seed"]): e["success"] for e in episodes}


def main(paths):
    runs = [outcomes(p) for p in paths]
    poses = set(runs[0])
    for path, run in zip(paths, runs):
        if set(run) != poses:
            sys.exit(f"{path} holds other poses than {paths[0]}")
        print(f"{path}: captured {sum(run.values())} of {len(run)}")
    counts = collections.Counter(sum(run[p] for run in runs) for p in poses)
    for k in range(len(runs) + 1):
        print(f"captured by exactly {k} of {len(runs)}: {counts[k]}")
    n = len(runs)
    print(f"by at least one: {sum(c for k, c in counts.items() if k >= 1)}, "
          f"by a majority: {sum(c for k, c in counts.items() if 2 * k > n)}, "
          f"by all: {counts[n]} (of {len(poses)})")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1:])
