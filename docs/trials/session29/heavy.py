#!/usr/bin/env python3
"""The heavily occluded apples against the rest, from `ff3d trial --json` files.

    python3 heavy.py RUN.json [RUN.json ...]

The simulator puts a cluster of leaves just in front of (towards the robot) the first
`heavy_occlusion_share` x apples of each scene (3 of 9 by default), so apple ids 0-2 are the
heavily occluded ones. Per planner: their fates, sphere-fitted share, least camera occlusion,
and the found apples' mean errors, for those and for the rest; all files pooled.
"""
import json
import statistics as st
import sys
from collections import Counter, defaultdict

HEAVY = 3

rows = defaultdict(list)
for path in sys.argv[1:]:
    for r in json.load(open(path))["results"]:
        rows[r["planner"]].extend(r["apple_outcomes"])

for planner, apples in rows.items():
    for heavy in (True, False):
        sel = [a for a in apples if (a["id"] < HEAVY) == heavy]
        found = [a for a in sel if a["fate"] == "found"]
        fitted = sum(a["estimate"]["sphere_fit"] for a in found)
        occ = [a["least_occlusion"] for a in sel]
        mean = lambda key: st.mean(a["estimate"][key] for a in found) if found else float("nan")
        print(f"{planner:>6} {'heavy' if heavy else 'other'}: {len(sel)} apples, found {len(found)} ({100 * len(found) / len(sel):.1f} %), "
              f"fitted {fitted} of found, least camera occlusion median {st.median(occ):.2f} (under 0.5: {sum(o < 0.5 for o in occ) / len(occ):.2f}), "
              f"found: centre {mean('centre_error_mm'):.2f} mm, diameter {mean('diameter_error_mm'):.2f} mm; fates {dict(Counter(a['fate'] for a in sel))}")
