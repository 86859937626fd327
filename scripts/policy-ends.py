#!/usr/bin/env python3
"""Prints a `capture train` run's metrics.jsonl as windows of the policy's own episodes.

Each row is a window of EVERY metrics lines (default 8): the env steps and updates at its end,
the critics' mean Q, α, the policy's entropy and its behaviour-cloning error on the last batch,
then how many of the policy environments' episodes ended in the window, how many of them had
captured the target, ended with a finger touching it in the approach, or at the time limit
(captured episodes go on to the time limit in training). The demonstrators' episodes are not
counted.

    scripts/policy-ends.py runs/default/metrics.jsonl [EVERY]
"""
import json
import sys

COUNTED = ("success", "arm_contact", "palm_contact", "finger_contact", "target_lost",
           "diverged", "time_limit")


def main(path, every):
    lines = [json.loads(line) for line in open(path)]
    rows = lines[::every]
    if rows[-1] is not lines[-1]:
        rows.append(lines[-1])
    print("| env steps | updates | mean Q | α | entropy | BC error | policy episodes | captured "
          "| finger touch | time limit |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    before = None
    for m in rows:
        ends = m["ends"]
        if before is not None:
            d = {k: ends[k] - before[k] for k in ends}
            print(f"| {m['env_steps']:,} | {m['updates']:,} | {m['mean_q']:.1f} | {m['alpha']:.4f} "
                  f"| {m['entropy']:.0f} | {m['bc_error']:.5f} | {sum(d[k] for k in COUNTED)} "
                  f"| {d['captured']} | {d['finger_contact']} | {d['time_limit']} |")
        before = ends


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 8)
