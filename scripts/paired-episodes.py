#!/usr/bin/env python3
"""Compares held-out evaluations pose by pose: for each later `evaluation.json`, how many
episodes it captured, and how many poses it captured that the first did not (gained) and
the first captured that it did not (lost), with the exact two-sided McNemar p of that split
(the binomial test of gained against lost at one half). The files must come from the same
`capture evaluate --scenarios … --episodes … --seed …`, so that the poses pair up.

    scripts/paired-episodes.py policies/bc-twist-dart/evaluation.json runs/eval-x/evaluation.json [...]
"""
import json
import math
import sys


def mcnemar_p(gained, lost):
    """Exact two-sided McNemar p: the chance of a split at least this uneven at one half."""
    n = gained + lost
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(gained, lost) + 1)) / 2**n
    return min(1.0, 2 * tail)


def outcomes(path):
    episodes = json.load(open(path))["episodes"]
    return {(e["scenario"], e["seed"]): e["success"] for e in episodes}


def main(first, later):
    base = outcomes(first)
    print(f"{first}: captured {sum(base.values())} of {len(base)}")
    for path in later:
        other = outcomes(path)
        if other.keys() != base.keys():
            sys.exit(f"{path} holds other poses than {first}")
        gained = sum(1 for k, won in other.items() if won and not base[k])
        lost = sum(1 for k, won in base.items() if won and not other[k])
        print(f"{path}: captured {sum(other.values())} of {len(other)}, "
              f"gained {gained}, lost {lost} (McNemar p = {mcnemar_p(gained, lost):.2g})")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
