#!/usr/bin/env python3
"""Sessions 56 and 57: fresh scenes 9000-9029 on the new scan pattern at every default of the trials'
headline (ten scans a view, threshold 5, `refine.min_visible` 0.15), NBV against the random
view, alone and pooled with the 60 scenes of 7000-7029 and 8000-8029; the apples' fates.
Scenes whose chunk has not finished for both planners are left out.

    python3 docs/trials/session56/summary.py"""
import os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import finished_runs as runs, fates, load, outcomes, paired, row  # noqa: E402

NBV = runs("session54/nbv_s*_scans10_min_visible15.json", "session55/nbv_s*_scans10_min_visible15.json", "session56/nbv_s*_scans10_min_visible15.json", "session57/nbv_s*_scans10_min_visible15.json")
RANDOM = runs("session55/random_s*_scans10_min_visible15.json", "session56/random_s*_scans10_min_visible15.json", "session57/random_s*_scans10_min_visible15.json")
nbv, random = load(NBV), load(RANDOM)
both = set(nbv) & set(random)
fresh = sorted(s for s in both if s >= 9000)
pick = lambda d, seeds: {s: d[s] for s in seeds}

print(f"fresh scenes: {len(fresh)} ({fresh[0]}-{fresh[-1]})" if fresh else "fresh scenes: none finished")
print("| scenes | planner | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for label, seeds in (("9000s (fresh)", fresh), ("all with both", sorted(both))):
    row(label, "NBV", pick(nbv, seeds))
    row("", "random view", pick(random, seeds))
    paired("", "NBV − random, paired", pick(nbv, seeds), pick(random, seeds))
print()
for name, paths in (("nbv", NBV), ("random", RANDOM)):
    print(f"{name}, fresh scenes: fates {fates(paths, set(fresh))}")
    apples = outcomes(paths, set(fresh))
    found = [a for a in apples.values() if a["fate"] == "found"]
    print(f"  found {len(found)} of {len(apples)}: {sum(1 for a in found if a['estimate']['sphere_fit'])} fitted, {sum(1 for a in found if not a['estimate']['sphere_fit'])} boxes")
