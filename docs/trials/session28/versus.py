#!/usr/bin/env python3
"""One planner's trial JSONs against another's on the same scenes, paired by trial and pooled.

    python3 versus.py A_PLANNER B_PLANNER A1.json:B1.json [A2.json:B2.json ...]

Each pair of files holds the same seed's scenes; A_PLANNER's results are taken from the first
file, B_PLANNER's from the second. Prints A − B per set and pooled (mean ± standard error over
the scenes; 'better' counts the scenes where A is better)."""
import json, math, sys

def load(path, planner):
    out = {}
    for r in json.load(open(path))["results"]:
        if str(r["planner"]) == planner:
            out[r["trial"]] = (r["centre_error_mm"], r["diameter_error_mm"], 100 * r["found_fraction"], r["false_positives"])
    return out

def ms(xs):
    xs = [x for x in xs if x == x]
    m = sum(xs) / len(xs)
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs)) if len(xs) > 1 else float("nan")
    return m, se

names = ["centre mm", "diameter mm", "found %", "FP / trial"]
pa, pb = sys.argv[1], sys.argv[2]
pooled = []
for pair in sys.argv[3:]:
    fa, fb = pair.split(":")
    a, b = load(fa, pa), load(fb, pb)
    common = sorted(set(a) & set(b))
    pooled += [(a[t], b[t]) for t in common]
    print(f"{fa} ({pa}) vs {fb} ({pb}): {len(common)} scenes")
    for k, name in enumerate(names):
        d = [a[t][k] - b[t][k] for t in common]
        better = sum(1 for x in d if (x > 0 if k == 2 else x < 0))
        print(f"  {name:12} {ms([a[t][k] for t in common])[0]:7.2f} vs {ms([b[t][k] for t in common])[0]:7.2f}   {pa} − {pb} {ms(d)[0]:+.2f} ± {ms(d)[1]:.2f} (better in {better} of {len(common)})")
if len(sys.argv) > 4:
    print(f"pooled: {len(pooled)} scenes")
    for k, name in enumerate(names):
        d = [x[k] - y[k] for x, y in pooled]
        better = sum(1 for v in d if (v > 0 if k == 2 else v < 0))
        print(f"  {name:12} {ms([x[k] for x, _ in pooled])[0]:7.2f} ± {ms([x[k] for x, _ in pooled])[1]:.2f} vs {ms([y[k] for _, y in pooled])[0]:7.2f} ± {ms([y[k] for _, y in pooled])[1]:.2f}   {pa} − {pb} {ms(d)[0]:+.2f} ± {ms(d)[1]:.2f} (better in {better} of {len(d)})")
