#!/usr/bin/env python3
"""The README's table of the current build's trials, from the trial JSONs in the repo.

    python3 docs/trials/session34/table.py

Each row pools sets of 30 scenes (seeds 7000-7029, 8000-8029, 9000-9029; the sweep with ten
scans a pose only 8000): mean ± standard error over the scenes of the per-trial means. The paired rows are NBV − baseline by scene
(the same scenes; 'better' counts the scenes where NBV is better)."""
import os, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from trialtable import files, load, paired, row  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
S33 = os.path.join(HERE, "..", "session33")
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
