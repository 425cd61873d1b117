#!/usr/bin/env python3
"""Per-scene differences of two NBV trial JSONs of the same scenes: how far the results of two runs that should agree (or nearly) lie apart."""
import json, sys, math
def load(p): return {r['trial']:r for r in json.load(open(p))['results'] if r['planner']=='nbv'}
a,b=load(sys.argv[1]),load(sys.argv[2])
ts=sorted(set(a)&set(b))
dc=[b[t]['centre_error_mm']-a[t]['centre_error_mm'] for t in ts]
dd=[b[t]['diameter_error_mm']-a[t]['diameter_error_mm'] for t in ts]
same_path=sum(1 for t in ts if max(abs(x-y) for p,q in zip(a[t]['camera_path'],b[t]['camera_path']) for x,y in zip(p,q))<1e-4)
m=lambda x:sum(x)/len(x)
rms=lambda x:math.sqrt(m([v*v for v in x]))
print(f"{len(ts)} trials: centre diff mean {m(dc):+.3f} rms {rms(dc):.3f} max {max(map(abs,dc)):.2f}; diameter diff rms {rms(dd):.3f}; camera paths within 0.1 mm: {same_path}; identical centre (1e-3 mm): {sum(1 for x in dc if abs(x)<1e-3)}")
