#!/usr/bin/env python3
"""Per-planner means of a trial JSON, and paired (by trial) differences against a base JSON."""
import json, sys, math
def load(p):
    d = json.load(open(p))
    out = {}
    for r in d["results"]:
        s = r.get("score", r)
        out.setdefault(str(r["planner"]), {})[r["trial"]] = dict(c=s["centre_error_mm"], d=s["diameter_error_mm"], f=s["found_fraction"], fp=s["false_positives"],
            seen=r["seen"], det=r["detected"], unc=r["unconfirmed"], unr=r["unreachable_views"], pt=r.get("planned_targets", 0), po=r.get("planned_targets_outside_frame", 0), found=s["found"], apples=s["apples"], fit=s["sphere_fitted"])
    return d, out
def ms(xs):
    xs = [x for x in xs if x == x]
    m = sum(xs) / len(xs)
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs)) if len(xs) > 1 else float("nan")
    return m, se
d, a = load(sys.argv[1])
b = load(sys.argv[2])[1] if len(sys.argv) > 2 else None
for pl, rs in a.items():
    t = sorted(rs)
    tot = lambda k: sum(rs[i][k] for i in t)
    print(f"{pl}: {len(t)} trials  centre {ms([rs[i]['c'] for i in t])[0]:.2f}  diam {ms([rs[i]['d'] for i in t])[0]:.2f}  found {100*ms([rs[i]['f'] for i in t])[0]:.1f}%  FP {ms([rs[i]['fp'] for i in t])[0]:.2f}  seen {tot('seen')} det {tot('det')} found {tot('found')}/{tot('apples')} unconf {tot('unc')} fitted {tot('fit')} unreachable {tot('unr')} planned {tot('pt')} outside {tot('po')}")
    if b and pl in b:
        common = [i for i in t if i in b[pl]]
        for k, name, sc in [("c", "centre", 1), ("d", "diam", 1), ("f", "found", 100), ("fp", "FP", 1)]:
            diffs = [sc * (rs[i][k] - b[pl][i][k]) for i in common]
            m, se = ms(diffs)
            better = sum(1 for x in diffs if (x < 0 if k != "f" else x > 0))
            print(f"   {name}: {m:+.2f} ± {se:.2f} (better in {better}/{len(common)})")
