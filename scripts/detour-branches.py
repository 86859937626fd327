#!/usr/bin/env python3
"""Splits held-out evaluations by the route `route = "detour"` plans at each pose: which IK
branch it bent a route to (0 = the first tried), whether the route bends, or the fallback
(`direct`, `rrt` or `blocked` from the quickest search).

For every episode of the first evaluation.json it asks the scripted controller, under
PLAN_CONFIG (default: the seeded detour teacher's config), for its plan through its debug log
(`capture env rollout`, stopped once the plan is logged), then prints how many episodes of
each kind each evaluation captured. Every evaluation must hold those episodes (the same
`--scenarios` and `--seed`; a longer one is matched on its first episodes).

    scripts/detour-branches.py docs/results/evaluations/scripted-twist-detour-seeded-base270/evaluation.json \
        docs/training/retired/bc-twist-detour/evaluation.json

With BRANCHES=FILE the plans are read from FILE when it exists and written to it otherwise.
"""
import collections
import json
import os
import sys

from plan_log import plan_fields

CONFIG = os.environ.get(
    "PLAN_CONFIG",
    "docs/results/evaluations/scripted-twist-detour-seeded-base270/config.toml")


def kind(fields):
    path = fields.get("path", "none")
    if path != "detour":
        return path
    bent = float(fields.get("bend_rad", 0)) > 1e-6
    return f"branch {fields.get('branch', '?')}" + (", bent" if bent else ", straight")


def main(paths):
    episodes = json.load(open(paths[0]))["episodes"]
    cache = os.environ.get("BRANCHES")
    if cache and os.path.exists(cache):
        plans = json.load(open(cache))
    else:
        plans = [plan_fields(e["scenario"], e["seed"], CONFIG) for e in episodes]
        if cache:
            json.dump(plans, open(cache, "w"))
    kinds = {(e["scenario"], e["seed"]): kind(p) for e, p in zip(episodes, plans)}
    bends = [float(p["bend_rad"]) for p in plans if p.get("path") == "detour"]
    print(f"{len(bends)} detour routes, {sum(b > 1e-6 for b in bends)} bent, "
          f"largest bend entry {max(bends, default=0):.2f} rad")
    names = sorted(set(kinds.values()))
    print("| route | poses | " + " | ".join(paths) + " |")
    print("|---|---|" + "---|" * len(paths))
    counts = []
    for path in paths:
        c = collections.defaultdict(lambda: [0, 0])
        for e in json.load(open(path))["episodes"]:
            k = kinds.get((e["scenario"], e["seed"]))
            if k is not None:
                c[k][0] += bool(e["success"])
                c[k][1] += 1
        counts.append(c)
    for name in names:
        poses = sum(1 for k in kinds.values() if k == name)
        print(f"| {name} | {poses} | " + " | ".join(str(c[name][0]) for c in counts) + " |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
