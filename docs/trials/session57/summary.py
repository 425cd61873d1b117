#!/usr/bin/env python3
"""Session 57: the paper's protocol (one scan a pose, threshold 1, every default) on 90 scenes:
7000-7029 from session 56, 8000-8029 and 9000-9029 from this session; NBV against the random
view and the fixed sweep, by block of 30 and pooled; the apples' fates.

    python3 docs/trials/session57/summary.py"""
import collections, json, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import load, paired, row  # noqa: E402

S56 = os.path.join(TRIALS, "session56")
RUNS = {
    "nbv": [os.path.join(S56, "nbv_s7000_scans1.json")] + [os.path.join(HERE, f"nbv_s{s}_scans1.json") for s in (8000, 9000)],
    "random": [os.path.join(S56, "random_sweep_s7000_scans1.json")] + [os.path.join(HERE, f"random_s{s}_scans1.json") for s in (8000, 9000)],
    "sweep": [os.path.join(S56, "random_sweep_s7000_scans1.json")] + [os.path.join(HERE, f"sweep_s{s}_scans1.json") for s in (8000, 9000)],
}
runs = {p: load(paths, p) for p, paths in RUNS.items()}
pick = lambda d, lo: {s: v for s, v in d.items() if lo <= s < lo + 1000}

print("| scenes | planner | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for label, lo in (("7000–7029 (session 56)", 7000), ("8000–8029", 8000), ("9000–9029", 9000)):
    n, r, w = (pick(runs[p], lo) for p in ("nbv", "random", "sweep"))
    row(label, "NBV", n)
    row("", "random view", r)
    paired("", "NBV − random, paired", n, r)
    row("", "fixed sweep", w)
    paired("", "NBV − sweep, paired", n, w)
row("all 90", "**NBV**", runs["nbv"])
row("", "random view", runs["random"])
paired("", "NBV − random, paired", runs["nbv"], runs["random"])
row("", "fixed sweep", runs["sweep"])
paired("", "NBV − sweep, paired", runs["nbv"], runs["sweep"])
print()
# Session 56's 7000 file holds the random view's and the sweep's trials both: by planner.
for p, paths in RUNS.items():
    c = collections.Counter()
    for path in paths:
        for r in json.load(open(path))["results"]:
            if r["planner"] == p:
                c.update(a["fate"] for a in r["apple_outcomes"])
    print(f"{p}: fates {dict(sorted(c.items()))} over {sum(c.values())} apples")
