#!/usr/bin/env python3
"""Session 59: the paper's protocol (one scan a pose, threshold 1, every default but
`detect.weights`) with the detector retrained on today's Lidar pattern, NBV
(`session58/one.sh`) against the random view (`session59/random.sh`) on the 90 scenes, and both
against the shipped detector's runs of sessions 56-57.

    python3 docs/trials/session59/summary.py"""
import collections, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import load, outcomes, paired, row  # noqa: E402

S58 = os.path.join(TRIALS, "session58")
LANES = (7000, 8000, 9000, 9015)
nbv_files = [os.path.join(S58, f"nbv_s{s}_scans1_p53.json") for s in LANES]
random_files = [p for p in (os.path.join(HERE, f"random_s{s}_scans1_p53.json") for s in LANES) if os.path.exists(p) and os.path.getsize(p) > 0]
# Session 56 ran the random view and the sweep in one file on 7000-7029.
shipped = {p: [os.path.join(TRIALS, "session56", f"{'nbv' if p == 'nbv' else 'random_sweep'}_s7000_scans1.json")] + [os.path.join(TRIALS, "session57", f"{p}_s{s}_scans1.json") for s in (8000, 9000)] for p in ("nbv", "random")}

nbv, rnd = load(nbv_files, "nbv"), load(random_files, "random")
print("| one scan a pose, threshold 1 | planner | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("retrained detector", "**NBV**", nbv)
row("", "random view", rnd)
paired("", "NBV − random, paired", nbv, rnd)
s_nbv, s_rnd = load(shipped["nbv"], "nbv"), load(shipped["random"], "random")
row("shipped detector (sessions 56–57)", "NBV", s_nbv)
row("", "random view", s_rnd)
paired("", "NBV − random, paired", s_nbv, s_rnd)
paired("retrained − shipped", "random view, paired", rnd, s_rnd)
print()
for label, paths in (("NBV, retrained", nbv_files), ("random, retrained", random_files)):
    o = outcomes(paths)
    print(f"{label}: fates {dict(sorted(collections.Counter(x['fate'] for x in o.values()).items()))} over {len(o)} apples")
