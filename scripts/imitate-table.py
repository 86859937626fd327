#!/usr/bin/env python3
"""Prints the rounds of a `capture imitate` run (its rounds.jsonl) as a Markdown table.

    scripts/imitate-table.py docs/training/imitate/bc/rounds.jsonl
"""
import json
import sys


def fmt(value, digits=4):
    return "–" if value is None else f"{value:.{digits}f}"


def main(path):
    print("| round | episodes (expert / policy) | expert captured | policy took over "
          "| policy captured | policy ended by a finger touch "
          "| error on new poses, the expert's rows | error on the policy's new rows | fit error "
          "| rows (env steps), of them the expert's | check captured (of 40) | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    with open(path) as lines:
        for line in lines:
            r = json.loads(line)
            check = sum(c[1] for c in r["check"]) if r.get("check") else None
            # Runs before the hand-over option: the policy acted from the start.
            took_over = r.get("policy_handed_over", r["policy_episodes"])
            print(f"| {r['round']} | {r['expert_episodes']} / {r['policy_episodes']} "
                  f"| {r['expert_captured']} | {took_over} | {r['policy_captured']} | {r['policy_finger_contacts']} "
                  f"| {fmt(r['error_on_new_expert_rows'])} | {fmt(r['error_on_new_policy_rows'])} "
                  f"| {fmt(r['fit_error'])} | {r['env_steps']:,} ({r['expert_env_steps']:,}) "
                  f"| {'–' if check is None else check} | {r['wall_s']:.0f} |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
