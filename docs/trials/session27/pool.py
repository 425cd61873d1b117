#!/usr/bin/env python3
"""Pooled per-scene means (± standard error) of several trial JSONs, and the pooled paired
differences against a base JSON for each: `pool.py NEW1.json:BASE1.json NEW2.json:BASE2.json ...`
(one planner per file, as `ff3d trial --planners P --json` writes)."""
import json, math, sys

def scenes(path):
    out = {}
    for r in json.load(open(path))["results"]:
        s = r.get("score", r)
        out[r["trial"]] = dict(c=s["centre_error_mm"], d=s["diameter_error_mm"], f=100 * s["found_fraction"], fp=s["false_positives"], fit=s["sphere_fitted"], found=s["found"])
    return out

def mean_se(xs):
    xs = [x for x in xs if x == x]
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs))

new_all, diffs = [], {k: [] for k in "c d f fp".split()}
for pair in sys.argv[1:]:
    new_path, base_path = pair.split(":")
    new, base = scenes(new_path), scenes(base_path)
    new_all += list(new.values())
    for t in new:
        if t in base:
            for k in diffs:
                diffs[k].append(new[t][k] - base[t][k])
print(f"{len(new_all)} scenes; fitted {sum(s['fit'] for s in new_all)} of {sum(s['found'] for s in new_all)} found")
for k, name in [("c", "centre mm"), ("d", "diameter mm"), ("f", "found %"), ("fp", "FP per trial")]:
    m, se = mean_se([s[k] for s in new_all])
    dm, dse = mean_se(diffs[k])
    print(f"  {name}: {m:.2f} ± {se:.2f}   paired against the base: {dm:+.2f} ± {dse:.2f} ({len(diffs[k])} scenes)")
