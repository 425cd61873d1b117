#!/usr/bin/env python3
"""Paired (by trial) differences between two planners of one trial JSON: pair.py FILE.json [A B]
(default nbv random and nbv sweep), or between one planner of two files: pair.py NEW.json BASE.json PLANNER."""
import json, sys, math

def by_trial(path, planner):
    out = {}
    for r in json.load(open(path))["results"]:
        if str(r["planner"]).lower() == planner:
            s = r.get("score", r)
            out[r["trial"]] = dict(centre=s["centre_error_mm"], diameter=s["diameter_error_mm"], found=100 * s["found_fraction"], fp=s["false_positives"])
    return out

def mean_se(xs):
    xs = [x for x in xs if x == x]
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs))

def compare(a, b, label):
    common = sorted(set(a) & set(b))
    print(f"{label} ({len(common)} paired trials)")
    for k in ["centre", "diameter", "found", "fp"]:
        d = [a[i][k] - b[i][k] for i in common]
        m, se = mean_se(d)
        better = sum(1 for x in d if (x > 0 if k == "found" else x < 0))
        print(f"  {k}: {mean_se([a[i][k] for i in common])[0]:.2f} vs {mean_se([b[i][k] for i in common])[0]:.2f}: {m:+.2f} ± {se:.2f} (first better in {better})")

args = sys.argv[1:]
if len(args) == 3 and args[1].endswith(".json"):
    compare(by_trial(args[0], args[2]), by_trial(args[1], args[2]), f"{args[2]}: {args[0]} - {args[1]}")
else:
    pairs = [(args[1], args[2])] if len(args) == 3 else [("nbv", "random"), ("nbv", "sweep")]
    for a, b in pairs:
        compare(by_trial(args[0], a), by_trial(args[0], b), f"{a} - {b}")
