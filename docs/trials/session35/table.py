#!/usr/bin/env python3
"""The README's table of the trials, from the trial JSONs in the repo.

    python3 docs/trials/session35/table.py

Each row pools sets of 30 scenes (seeds 7000-7029, 8000-8029, 9000-9029): mean ± standard
error over the scenes of the per-trial means. The paired rows are differences by scene (the
same scenes; 'better' counts the scenes where the first is better). NBV with ten scans a pose
was run with session 35's build (9a81765: the leaf gap scaled by the incidence); the other
rows with session 33's (d0b4d8f), as the planner column says."""
import os, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from trialtable import files, load, paired, row  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
S33 = os.path.join(HERE, "..", "session33")
S34 = os.path.join(HERE, "..", "session34")
ALL, TWO = (7000, 8000, 9000), (7000, 8000)
ten = {
    "nbv": load(files(HERE, "nbv_s{seed}_scans10.json", ALL)),
    "random": load(files(HERE, "random_s{seed}_scans10.json", ALL)),
    "nbv_before": load(files(S34, "nbv_s{seed}_scans10.json", TWO) + [os.path.join(S33, "nbv_s9000_scans10_obs5_confnb.json")]),
    "random_before": load(files(S34, "random_s{seed}_scans10.json", ALL)),
    "sweep_before": load(files(S34, "sweep_s{seed}_scans10.json", (8000,))),
}
five = {
    "nbv": load(files(S33, "nbv_s{seed}_confnb.json", ALL)),
    "sweep": load(files(S33, "sweep_s{seed}_confnb.json", TWO)),
}
print("| scans a pose, `map.min_observations` | planner (build) | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("10, 5", "**NBV** (9a81765)", ten["nbv"])
row("", "random view (9a81765)", ten["random"])
paired("", "NBV − random, paired (9a81765)", ten["nbv"], ten["random"])
row("", "NBV (d0b4d8f)", ten["nbv_before"])
paired("", "NBV, 9a81765 − d0b4d8f, paired", ten["nbv"], ten["nbv_before"])
row("", "random view (d0b4d8f)", ten["random_before"])
paired("", "NBV (9a81765) − random (d0b4d8f), paired", ten["nbv"], ten["random_before"])
paired("", "NBV − random, paired (d0b4d8f)", ten["nbv_before"], ten["random_before"])
row("", "fixed sweep (d0b4d8f)", ten["sweep_before"])
paired("", "NBV − sweep, paired (d0b4d8f)", ten["nbv_before"], ten["sweep_before"])
row("5, 3", "NBV (d0b4d8f)", five["nbv"])
row("", "fixed sweep (d0b4d8f)", five["sweep"])
paired("", "NBV − sweep, paired (d0b4d8f)", five["nbv"], five["sweep"])
paired("10, 5 against 5, 3", "NBV, paired (d0b4d8f)", ten["nbv_before"], five["nbv"])
