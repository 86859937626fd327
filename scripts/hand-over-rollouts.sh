#!/usr/bin/env bash
# Rolls a policy out from hand-overs: for each distance D and each seed, the scripted
# controller acts until the grasp centre is first within D of P and the policy from then on
# (`capture env rollout --hand-over D`, scenario `random`), and the episode's summary record is
# kept. Prints one JSON line per episode, {"hand_over": D, "data": <summary>}, then a count per
# distance on stderr. D = 0 is the policy from the start.
#
# Usage: scripts/hand-over-rollouts.sh CAPTURE_BINARY POLICY FIRST_SEED LAST_SEED D... > out.jsonl
set -euo pipefail
bin=$1 policy=$2 first=$3 last=$4
shift 4
out=$(mktemp)
for d in "$@"; do
  for seed in $(seq "$first" "$last"); do
    "$bin" env rollout --policy "$policy" --scenario random --seed "$seed" --hand-over "$d" --json \
      2>/dev/null | tail -1 | sed "s/^/{\"hand_over\":$d,\"data\":/; s/\$/}/"
  done
done | tee "$out"
python3 - "$out" >&2 <<'PY'
import collections, json, sys
by = collections.defaultdict(list)
for line in open(sys.argv[1]):
    if line.strip():
        row = json.loads(line)
        by[row["hand_over"]].append(row["data"])
for d, episodes in by.items():
    ends = collections.Counter(e["end"] for e in episodes)
    captured = sum(e["success"] for e in episodes)
    print(f"hand-over {d} m: {captured}/{len(episodes)} captured; ends {dict(ends)}")
PY
rm -f "$out"
