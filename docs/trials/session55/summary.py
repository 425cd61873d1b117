#!/usr/bin/env python3
"""Session 55: `refine.min_visible` 0.15 against the default 0.3 on Table 2's ten-scan rows
(new scan pattern, threshold 5), NBV and the random view, on the scenes run with both
(7000-7029 and 8000-8029; session 56 ran 7020-7029 at 0.15); the paired differences; the apples' fates and the
fitted / box split of the found apples.

    python3 docs/trials/session55/summary.py"""
import os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import finished_runs as runs, fates, load, mean, outcomes, paired, row  # noqa: E402

DEFAULT = {
    "nbv": runs("session52/nbv_s70*_scans10_golden.json", "session54/nbv_s80[0-9][0-9]_scans10.json"),
    "random": runs("session53/random_s70*_scans10.json", "session54/random_s80[0-9][0-9]_scans10.json"),
}
MV15 = {
    "nbv": runs("session54/nbv_s*_scans10_min_visible15.json", "session55/nbv_s*_scans10_min_visible15.json",
                "session56/nbv_s*_scans10_min_visible15.json"),
    "random": runs("session55/random_s*_scans10_min_visible15.json", "session56/random_s*_scans10_min_visible15.json"),
}
default = {p: load(paths) for p, paths in DEFAULT.items()}
mv15 = {p: load(paths) for p, paths in MV15.items()}
# Only scenes both planners ran at both settings, so every row is over the same scenes.
common = set.intersection(*(set(d) for d in list(default.values()) + list(mv15.values())))
pick = lambda d: {s: v for s, v in d.items() if s in common}
blocks = sorted({s // 1000 * 1000 for s in common})

print(f"{len(common)} scenes ({', '.join(f'{b}s: {sum(1 for s in common if s // 1000 * 1000 == b)}' for b in blocks)})")
print("| planner | min_visible | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for p, name in (("nbv", "NBV"), ("random", "random view")):
    row(name, "0.3 (default)", pick(default[p]))
    row("", "0.15", pick(mv15[p]))
    paired("", "0.15 − 0.3, paired", pick(mv15[p]), pick(default[p]))
paired("NBV − random", "0.15", pick(mv15["nbv"]), pick(mv15["random"]))
paired("NBV − random", "0.3", pick(default["nbv"]), pick(default["random"]))

print()
for label, setting in (("0.3", DEFAULT), ("0.15", MV15)):
    for p, paths in setting.items():
        apples = outcomes(paths, common)
        found = [a for a in apples.values() if a["fate"] == "found"]
        fitted = [a for a in found if a["estimate"]["sphere_fit"]]
        boxed = [a for a in found if not a["estimate"]["sphere_fit"]]
        e = lambda xs, k: mean([a["estimate"][k] for a in xs])
        print(f"{p} {label}: {len(apples)} apples, fates {fates(paths, common)}; found {len(found)}: "
              f"{len(fitted)} fitted ({e(fitted, 'centre_error_mm'):.2f} / {e(fitted, 'diameter_error_mm'):.2f} mm), "
              f"{len(boxed)} boxes ({e(boxed, 'centre_error_mm'):.2f} / {e(boxed, 'diameter_error_mm'):.2f} mm)")

# The random view's poses do not depend on the map, so its scenes are seen from the same views
# at both settings: what changes is only which fits are trusted (and what the map fuses).
seeds = set(default["random"]) & set(mv15["random"])
a, b = outcomes(DEFAULT["random"], seeds), outcomes(MV15["random"], seeds)
same = [k for k in a if k in b]
moved = sum(1 for k in same if a[k]["fate"] != b[k]["fate"])
views = sum(1 for k in same if a[k]["max_lidar_points"] != b[k]["max_lidar_points"])
print(f"\nrandom view, {len(same)} apples at both settings: {moved} changed fate, {views} were seen with other return counts")
changed = [k for k in same if a[k]["fate"] == "found" == b[k]["fate"] and a[k]["estimate"]["sphere_fit"] != b[k]["estimate"]["sphere_fit"]]
for label, key in (("centre", "centre_error_mm"), ("diameter", "diameter_error_mm")):
    d = [b[k]["estimate"][key] - a[k]["estimate"][key] for k in changed]
    before, after = mean([a[k]["estimate"][key] for k in changed]), mean([b[k]["estimate"][key] for k in changed])
    print(f"  {len(changed)} found apples changed between box and fit ({sum(1 for k in changed if b[k]['estimate']['sphere_fit'])} to a fit): {label} {before:.2f} -> {after:.2f} mm, "
          f"better in {sum(1 for x in d if x < 0)}, worse by more than 2 mm in {sum(1 for x in d if x > 2)}")
rest = [k for k in same if a[k]["fate"] == "found" == b[k]["fate"] and k not in changed]
print(f"  the other {len(rest)} found apples: centre {mean([b[k]['estimate']['centre_error_mm'] - a[k]['estimate']['centre_error_mm'] for k in rest]):+.3f} mm, "
      f"diameter {mean([b[k]['estimate']['diameter_error_mm'] - a[k]['estimate']['diameter_error_mm'] for k in rest]):+.3f} mm on average")
