#!/usr/bin/env python3
"""The README's table of the current build's trials, from the trial JSONs in the repo.

    python3 docs/trials/session34/table.py

Each row pools sets of 30 scenes (seeds 7000-7029, 8000-8029, 9000-9029; the sweep with ten
scans a pose only 8000): mean ± standard error over the scenes of the per-trial means. The paired rows are NBV − baseline by scene
(the same scenes; 'better' counts the scenes where NBV is better)."""
import json, math, os

HERE = os.path.dirname(os.path.abspath(__file__))
S33 = os.path.join(HERE, "..", "session33")
FIGURES = ("centre_error_mm", "diameter_error_mm", "found_fraction", "false_positives")

def load(paths):
    """Per scene seed: the four figures (found in %)."""
    out = {}
    for path in paths:
        for r in json.load(open(path))["results"]:
            f = [r[k] for k in FIGURES]
            f[2] *= 100
            out[r["seed"]] = f
    return out

def mean_se(xs):
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs))

def row(label, planner, scenes):
    cells = []
    for k, unit in enumerate((" mm", " mm", " %", "")):
        m, se = mean_se([v[k] for v in scenes.values()])
        cells.append(f"{m:.2f}" if k == 3 else f"{m:.1f} ± {se:.1f}{unit}" if k == 2 else f"{m:.2f} ± {se:.2f}{unit}")
    print(f"| {label} | {planner} | {len(scenes)} | " + " | ".join(cells) + " |")

def paired(label, planner, a, b):
    common = sorted(set(a) & set(b))
    cells = []
    for k, unit in enumerate((" mm", " mm", " points", "")):
        d = [a[t][k] - b[t][k] for t in common]
        m, se = mean_se(d)
        better = sum(1 for x in d if (x > 0 if k == 2 else x < 0))
        figure = f"{m:+.1f} ± {se:.1f}{unit}" if k == 2 else f"{m:+.2f} ± {se:.2f}{unit}"
        cells.append(figure + (f" ({better} of {len(common)})" if k == 0 else ""))
    print(f"| {label} | {planner} | {len(common)} | " + " | ".join(cells) + " |")

def files(directory, pattern, seeds):
    return [os.path.join(directory, pattern.format(seed=s)) for s in seeds]

ALL, TWO = (7000, 8000, 9000), (7000, 8000)
ten = {
    "nbv": load(files(HERE, "nbv_s{seed}_scans10.json", TWO) + [os.path.join(S33, "nbv_s9000_scans10_obs5_confnb.json")]),
    "random": load(files(HERE, "random_s{seed}_scans10.json", ALL)),
    "sweep": load(files(HERE, "sweep_s{seed}_scans10.json", (8000,))),
}
five = {
    "nbv": load(files(S33, "nbv_s{seed}_confnb.json", ALL)),
    "sweep": load(files(S33, "sweep_s{seed}_confnb.json", TWO)),
}
print("| scans a pose, `map.min_observations` | planner | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
label = "10, 5"
row(label, "**NBV**", ten["nbv"])
row("", "random view", ten["random"])
row("", "fixed sweep", ten["sweep"])
paired("", "NBV − random, paired", ten["nbv"], ten["random"])
paired("", "NBV − sweep, paired", ten["nbv"], ten["sweep"])
row("5, 3", "NBV", five["nbv"])
row("", "fixed sweep", five["sweep"])
paired("", "NBV − sweep, paired", five["nbv"], five["sweep"])
paired("10, 5 against 5, 3", "NBV, paired", ten["nbv"], five["nbv"])
paired("", "fixed sweep, paired", ten["sweep"], five["sweep"])
