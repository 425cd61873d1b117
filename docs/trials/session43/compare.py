#!/usr/bin/env python3
"""Session 43: NBV with one detector pass a scan (`detect.grid_shifts` 1) against session 35's
run with the default two, ten scans a pose, threshold 5, the scenes both have; and the apples'
fates in each.

    python3 docs/trials/session43/compare.py
"""
import glob, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from trialtable import fates, load, paired, row  # noqa: E402

one = sorted(p for p in glob.glob(os.path.join(HERE, "nbv_s*_scans10_gs1.json")) if os.path.getsize(p))
two = [os.path.join(HERE, "..", "session35", f"nbv_s{s}_scans10.json") for s in (7000, 8000)]
a, b = load(one), load(two)
b = {s: v for s, v in b.items() if s in a}
print("| setting | planner | scenes | centre | diameter | found | FP |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("one pass (`detect.grid_shifts` 1)", "NBV", a)
row("two passes (default; session 35)", "NBV", b)
paired("one − two, paired", "NBV", a, b)

print("fates, one pass:", fates(one, set(a)))
print("fates, two passes:", fates(two, set(a)))
