#!/usr/bin/env python3
"""Session 54: Table 2's ten-scan rows on the new scan pattern over 60 scenes (7000-7029 from
sessions 52 and 53, 8000-8029 from this one), the scene blocks apart, the paired NBV - random
rows, the apples' fates and how the found apples' errors split between those with a trusted
sphere fit and those without.

    python3 docs/trials/session54/summary.py"""
import glob, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import fates, load, mean, outcomes, paired, row  # noqa: E402

RUNS = {
    "nbv": sorted(glob.glob(os.path.join(TRIALS, "session52", "nbv_s70*_scans10_golden.json"))) + sorted(glob.glob(os.path.join(HERE, "nbv_s80[0-9][0-9]_scans10.json"))),
    "random": sorted(glob.glob(os.path.join(TRIALS, "session53", "random_s70*_scans10.json"))) + sorted(glob.glob(os.path.join(HERE, "random_s80[0-9][0-9]_scans10.json"))),
}
scenes = {p: load(paths) for p, paths in RUNS.items()}

print("| scenes | planner | n | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for label, lo in (("7000–7029", 7000), ("8000–8029", 8000), ("both", None)):
    pick = {p: {s: v for s, v in sc.items() if lo is None or lo <= s < lo + 1000} for p, sc in scenes.items()}
    row(label, "NBV", pick["nbv"])
    row("", "random view", pick["random"])
    paired("", "NBV − random, paired", pick["nbv"], pick["random"])

print()
for planner, paths in RUNS.items():
    apples = outcomes(paths)
    fate = fates(paths, {seed for seed, _ in apples})
    found = [a for a in apples.values() if a["fate"] == "found"]
    fitted = [a for a in found if a["estimate"]["sphere_fit"]]
    boxed = [a for a in found if not a["estimate"]["sphere_fit"]]
    e = lambda xs, k: mean([a["estimate"][k] for a in xs])
    print(f"{planner}: {len(apples)} apples, fates {fate}; found {len(found)}: "
          f"{len(fitted)} fitted ({e(fitted, 'centre_error_mm'):.2f} / {e(fitted, 'diameter_error_mm'):.2f} mm), "
          f"{len(boxed)} boxes ({e(boxed, 'centre_error_mm'):.2f} / {e(boxed, 'diameter_error_mm'):.2f} mm; "
          f"{sum(a['estimate']['diameter_error_mm'] for a in boxed) / max(len(found), 1):.2f} mm of the apple-mean diameter error "
          f"{e(found, 'diameter_error_mm'):.2f})")
