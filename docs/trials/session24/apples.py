#!/usr/bin/env python3
"""Per-apple summaries of `ff3d trial --json` output (the `apple_outcomes` of each trial).

    python3 apples.py RUN.json            # fates, errors by fit and by best visible share
    python3 apples.py NEW.json BASE.json  # the same apples in both runs, paired

Apples are keyed by (seed, planner, apple id), so two runs of the same scenes pair up apple
by apple. Pairing on the apples both runs found takes survivorship out of a comparison: an
apple one run lost no longer moves that run's mean.
"""
import json
import math
import sys
from collections import Counter


def load(path):
    out = {}
    for r in json.load(open(path))["results"]:
        for a in r["apple_outcomes"]:
            out[(r["seed"], r["planner"], a["id"])] = a
    return out


def mean_se(xs):
    if not xs:
        return float("nan"), float("nan")
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, float("nan")
    var = sum((x - m) ** 2 for x in xs) / (len(xs) - 1)
    return m, math.sqrt(var / len(xs))


def fmt(xs):
    m, se = mean_se(xs)
    return f"{m:6.2f} ± {se:4.2f} (n {len(xs)})"


BINS = [(0.0, 0.3), (0.3, 0.4), (0.4, 0.5), (0.5, 0.7), (0.7, 1.01)]


def summary(run):
    print("fates:", dict(Counter(a["fate"] for a in run.values())), "of", len(run))
    found = [a for a in run.values() if a["fate"] == "found"]
    for label, keep in [("all found", lambda e: True), ("sphere fit", lambda e: e["sphere_fit"]), ("no trusted fit", lambda e: not e["sphere_fit"])]:
        es = [a["estimate"] for a in found if keep(a["estimate"])]
        print(f"{label:>15}: centre {fmt([e['centre_error_mm'] for e in es])}  diameter {fmt([e['diameter_error_mm'] for e in es])}"
              f"  detections' own: {fmt([e['detected_centre_error_mm'] for e in es])} / {fmt([e['detected_diameter_error_mm'] for e in es])}")
    print("found apples by their fit's best visible share (reported estimate; detections' own):")
    for lo, hi in BINS:
        es = [a["estimate"] for a in found if lo <= a["estimate"]["best_visible"] < hi]
        fitted = sum(e["sphere_fit"] for e in es)
        print(f"  [{lo:.1f}, {hi:.1f}): {len(es):4d} ({fitted} fitted)  centre {fmt([e['centre_error_mm'] for e in es])}  diameter {fmt([e['diameter_error_mm'] for e in es])}"
              f"  | {fmt([e['detected_centre_error_mm'] for e in es])} / {fmt([e['detected_diameter_error_mm'] for e in es])}")


def paired(new, base):
    keys = sorted(set(new) & set(base))
    both = [k for k in keys if new[k]["fate"] == "found" and base[k]["fate"] == "found"]
    print(f"apples in both runs: {len(keys)}; found by both: {len(both)}")
    for field in ["centre_error_mm", "diameter_error_mm"]:
        n = [new[k]["estimate"][field] for k in both]
        b = [base[k]["estimate"][field] for k in both]
        d = [x - y for x, y in zip(n, b)]
        print(f"  {field}: new {mean_se(n)[0]:.2f}, base {mean_se(b)[0]:.2f}, new - base {fmt(d)}")
    fit = Counter((new[k]["estimate"]["sphere_fit"], base[k]["estimate"]["sphere_fit"]) for k in both)
    print("  (new fitted, base fitted):", dict(fit))
    for nf, bf in sorted(fit):
        ks = [k for k in both if (new[k]["estimate"]["sphere_fit"], base[k]["estimate"]["sphere_fit"]) == (nf, bf)]
        dc = [new[k]["estimate"]["centre_error_mm"] - base[k]["estimate"]["centre_error_mm"] for k in ks]
        dd = [new[k]["estimate"]["diameter_error_mm"] - base[k]["estimate"]["diameter_error_mm"] for k in ks]
        print(f"    new {'fit' if nf else 'box'}, base {'fit' if bf else 'box'}: centre {fmt(dc)}  diameter {fmt(dd)}")
    for name, a, b in [("found by new only", new, base), ("found by base only", base, new)]:
        ks = [k for k in keys if a[k]["fate"] == "found" and b[k]["fate"] != "found"]
        other = Counter(b[k]["fate"] for k in ks)
        es = [a[k]["estimate"] for k in ks]
        print(f"  {name}: {len(ks)} (the other run: {dict(other)}); their errors there: centre {fmt([e['centre_error_mm'] for e in es])}, diameter {fmt([e['diameter_error_mm'] for e in es])}")


if __name__ == "__main__":
    runs = [load(p) for p in sys.argv[1:]]
    for p, r in zip(sys.argv[1:], runs):
        print(f"== {p}")
        summary(r)
    if len(runs) == 2:
        print("== paired")
        paired(*runs)
