#!/usr/bin/env bash
# Replays, step by step, the episodes of a hand-over-rollouts.sh file that ended at the time
# limit, and prints for each: its closest approach to P after the hand-over (and o_p there),
# where it ended, the arm's joint angles at the end and their least margin to a joint limit.
#
# Usage: scripts/hand-over-stalls.sh CAPTURE_BINARY POLICY ROLLOUTS.jsonl D
set -euo pipefail
bin=$1 policy=$2 file=$3 d=$4
echo "# seed target end; closest approach to P after the hand-over (o_p there, rad); the end; the arm joint angles at the end (deg) and the least margin to a joint limit (±180/±120/±160/±180/±125/±180 deg)"
seeds=$(python3 -c "
import json, sys
rows = [json.loads(l)['data'] for l in open(sys.argv[1]) if l.strip()]
print(' '.join(str(r['seed']) for r in rows if r['end'] == 'time_limit'))" "$file")
for seed in $seeds; do
  "$bin" env rollout --policy "$policy" --scenario random --seed "$seed" --hand-over "$d" --json \
    2>/dev/null | python3 -c "
import json, math, sys
rows = [json.loads(l) for l in sys.stdin]
steps, summary = rows[:-1], rows[-1]
after = steps[summary['handed_over_at']:]
closest = min(after, key=lambda r: r['d_p'])
limits = [180, 120, 160, 180, 125, 180]
q = [math.degrees(x) for x in steps[-1]['joint_positions'][:6]]
margin = min(l - abs(v) for l, v in zip(limits, q))
print(summary['seed'], summary['target'], summary['end'],
      'min d_p %.3f (o_p %.3f at it)' % (closest['d_p'], closest['o_p']),
      'end d_p %.3f o_p %.3f' % (steps[-1]['d_p'], steps[-1]['o_p']),
      'q_end deg', [round(v) for v in q], 'least margin to a limit %d deg' % margin)"
done
