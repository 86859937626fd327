#!/usr/bin/env python3
"""Compares which way the arm's base joint turns under a policy and under the scripted
controller, episode by episode, on the held-out episodes of an evaluation.

For each of the first N episodes per target of EVALUATION (an evaluation.json of a policy), it
replays the episode with `capture env rollout` twice: with the policy (POLICY, a checkpoint)
and with the scripted controller (under CONFIG), and prints the base joint's start angle, the
largest turn either way under each, where each ended it, and how each episode ended. A base
turn is counted as the same way when both move it in the same direction by more than 0.3 rad
(or neither moves it that far).

    scripts/base-turns.py CAPTURE POLICY CONFIG EVALUATION N
"""
import collections
import json
import subprocess
import sys


def rollout(capture, scenario, seed, policy, config):
    cmd = [capture, "env", "rollout", "--scenario", scenario, "--seed", str(seed),
           "--policy", policy, "--json"]
    if config:
        cmd += ["--config", config]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    steps = [json.loads(line) for line in out.splitlines() if line.startswith('{"record":"step"')]
    base = [s["joint_positions"][0] for s in steps]
    end = next((json.loads(l) for l in out.splitlines() if '"record":"summary"' in l), {})
    return base, end.get("end") or end.get("end_reason") or "?"


def turn(base):
    up, down = max(base) - base[0], base[0] - min(base)
    if max(up, down) < 0.3:
        return 0
    return 1 if up >= down else -1


def main():
    capture, policy, config, evaluation, n = sys.argv[1:6]
    n = int(n)
    episodes = json.load(open(evaluation))["episodes"]
    taken = collections.Counter()
    table = collections.Counter()
    print("| target | seed | base at start | policy: turn, end | scripted: turn, end |")
    print("|---|---|---|---|---|")
    for e in episodes:
        if taken[e["target"]] >= n:
            continue
        taken[e["target"]] += 1
        mine, my_end = rollout(capture, e["scenario"], e["seed"], policy, None)
        theirs, their_end = rollout(capture, e["scenario"], e["seed"], "scripted", config)
        same = turn(mine) == turn(theirs)
        table[(e["success"], same)] += 1
        print(f"| {e['target']} | {e['seed']} | {mine[0]:.2f} | {turn(mine):+d} to {mine[-1]:.2f}, "
              f"{e['end']} | {turn(theirs):+d} to {theirs[-1]:.2f}, {their_end} |")
    print()
    print("| policy captured | base turned the scripted controller's way | episodes |")
    print("|---|---|---|")
    for (success, same), count in sorted(table.items()):
        print(f"| {success} | {same} | {count} |")


if __name__ == "__main__":
    main()
