#!/usr/bin/env python3
"""Where the hand stopped in the time-limit failures of `capture evaluate` files (their
`end_d_p_mm`): held outside the 8 cm switch radius (< 150 mm), near the 0.3 m stand-off of the
scripted approach, or in the enclose stage. Usage: scripts/time-limit-ends.py EVALUATION.json..."""
import json, sys

for path in sys.argv[1:]:
    e = json.load(open(path))['episodes']
    tl = [x for x in e if x['end'] == 'time_limit' and not x['success']]
    switch = [x for x in tl if x['position_error_mm'] is None and x['end_d_p_mm'] < 150]
    standoff = [x for x in tl if x['position_error_mm'] is None and x['end_d_p_mm'] >= 150]
    enclosing = [x for x in tl if x['position_error_mm'] is not None]
    fails = sum(not x['success'] for x in e)
    print(path, 'failures', fails, 'time limits', len(tl), 'held outside the switch (<150 mm)', len(switch),
          'held near the stand-off', len(standoff), sorted(round(x['end_d_p_mm']) for x in standoff),
          'in enclose', len(enclosing))
