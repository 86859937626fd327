#!/usr/bin/env python3
"""Prints how the episodes of `capture evaluate` runs ended, one row per evaluation.json.

Columns: episodes captured; episodes ended by a finger touching the target in the approach, and
of them those with the grasp centre 1 m or more from P at the end (`end_d_p_mm`); episodes
that reached the time limit without a capture; and the median attitude error when enclosing
began, per target type, in degrees.

    scripts/end-reasons.py policies/bc-twist-dart/evaluation.json [more evaluation.json ...]
"""
import json
import sys


def median(values):
    values = sorted(values)
    return values[len(values) // 2] if values else None


def row(path):
    episodes = json.load(open(path))["episodes"]
    touches = [e for e in episodes if e["end"] == "finger_contact"]
    far = [e for e in touches if e["end_d_p_mm"] >= 1000]
    stalled = [e for e in episodes if e["end"] == "time_limit" and not e["success"]]
    attitude = {}
    for e in episodes:
        if e["orientation_error_deg"] is not None:
            attitude.setdefault(e["target"], []).append(e["orientation_error_deg"])
    medians = ", ".join(f"{t} {median(v):.2f}" for t, v in attitude.items())
    captured = sum(int(e["success"]) for e in episodes)
    return (f"| {path} | {captured}/{len(episodes)} | {len(touches)} ({len(far)}) "
            f"| {len(stalled)} | {medians} |")


def main(paths):
    print("| evaluation | captured | finger touch (>= 1 m from P) | time limit, not captured "
          "| median attitude error at enclosing, deg |")
    print("|---|---|---|---|---|")
    for path in paths:
        print(row(path))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
