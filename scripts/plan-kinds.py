#!/usr/bin/env python3
"""Splits held-out evaluations by the scripted controller's pre-grasp route at each pose.

For every episode of the first evaluation.json it asks the scripted controller (its debug log,
through `capture env rollout`, stopped after the plan) which route it plans to the pre-grasp
angles at that pose: `direct` (a straight joint-space segment to an IK solution), `raised`,
`via` (through a point out on the approach axis, `route = "consistent"` only), `rrt` (a
shortcut RRT-Connect path) or `blocked` (none found); under `route = "consistent"`, a kind
ending in `-fallback` is a plan of the quickest search, where the one branch had no route.
It then prints, per target and route, how many episodes each evaluation captured, and then for each evaluation how its
episodes ended: finger contacts by the hand's distance from g at the end, time limits far from
g, the median decision of the far contacts and the median attitude error when enclosing began.
Every evaluation must hold the same episodes (the same `--scenarios`, `--episodes` and `--seed`).

    scripts/plan-kinds.py docs/training/retired/bc-teacher/evaluation.json [more evaluation.json ...]

With ROUTES=FILE the routes are read from FILE when it exists and written to it otherwise
(a JSON list, one per episode), so that later calls on the same episodes skip the planning.
With PLAN_CONFIG=FILE the controller plans under that config (its `[task.scripted] route`)
instead of docs/results/evaluations/scripted-joint-velocity/config.toml.
"""
import collections
import json
import os
import re
import sys

from plan_log import plan_fields

CONFIG = os.environ.get(
    "PLAN_CONFIG", "docs/results/evaluations/scripted-joint-velocity/config.toml")
CONSISTENT = re.search(r'^route\s*=\s*"consistent"', open(CONFIG).read(), re.M) is not None


def route(scenario, seed):
    """The route the scripted controller plans for the episode `seed` of `scenario`."""
    fields = plan_fields(scenario, seed, CONFIG)
    kind = fields.get("path")
    if kind is None:
        return "none"
    # Under `route = "consistent"`, a plan of the quickest search is its fallback.
    if CONSISTENT and fields.get("route") != "consistent":
        kind += "-fallback"
    return kind


def main(paths):
    runs = [json.load(open(p))["episodes"] for p in paths]
    keys = [(e["scenario"], e["seed"]) for e in runs[0]]
    for path, episodes in zip(paths, runs):
        if [(e["scenario"], e["seed"]) for e in episodes] != keys:
            sys.exit(f"{path} holds other episodes than {paths[0]}")
    cache = os.environ.get("ROUTES")
    if cache and os.path.exists(cache):
        kinds = json.load(open(cache))
        if len(kinds) != len(keys):
            sys.exit(f"{cache} holds {len(kinds)} routes for {len(keys)} episodes")
    else:
        kinds = [route(scenario, seed) for scenario, seed in keys]
        if cache:
            json.dump(kinds, open(cache, "w"))
    print("| target | route | episodes | " + " | ".join(paths) + " |")
    print("|---|---|---|" + "---|" * len(paths))
    table = collections.defaultdict(lambda: [0] * (1 + len(paths)))
    for i, kind in enumerate(kinds):
        target = runs[0][i]["target"]
        for key in [(target, kind), ("all", kind)]:
            row = table[key]
            row[0] += 1
            for j, episodes in enumerate(runs):
                row[1 + j] += int(episodes[i]["success"])
    for (target, kind), row in sorted(table.items()):
        print(f"| {target} | {kind} | {row[0]} | " + " | ".join(str(c) for c in row[1:]) + " |")
    print()
    print("| evaluation | finger contacts | >= 1 m from g | 0.4-1 m | < 0.4 m | time limits >= 1 m "
          "| median decision of the contacts >= 1 m | median attitude error at enclosing, deg "
          "| captured |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path, episodes in zip(paths, runs):
        print(f"| {path} | " + " | ".join(str(v) for v in ends(episodes)) + " |")


def median(values):
    values = sorted(values)
    return values[len(values) // 2] if values else "-"


def ends(episodes):
    """How the episodes ended, by the hand's distance from g (m) at the end."""
    far = 1000.0
    contacts = [e for e in episodes if e["end"] == "finger_contact"]
    far_contacts = [e for e in contacts if e["end_d_p_mm"] >= far]
    attitude = [e["orientation_error_deg"] for e in episodes
                if e["orientation_error_deg"] is not None]
    return [
        len(contacts),
        len(far_contacts),
        sum(1 for e in contacts if 400 <= e["end_d_p_mm"] < far),
        sum(1 for e in contacts if e["end_d_p_mm"] < 400),
        sum(1 for e in episodes if e["end"] == "time_limit" and e["end_d_p_mm"] >= far),
        median([e["steps"] for e in far_contacts]),
        "-" if not attitude else f"{median(attitude):.1f}",
        sum(int(e["success"]) for e in episodes),
    ]


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
