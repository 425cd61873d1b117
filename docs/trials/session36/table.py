#!/usr/bin/env python3
"""The README's table of the trials, from the trial JSONs in the repo.

    python3 docs/trials/session36/table.py

Session 36's rows first, then session 35's table (docs/trials/session35/table.py) below them.
fa7de41 is session 36's build: session 35's code (9a81765) plus `map.crop_box_m`, which is
off by default, so without the box it runs exactly as 9a81765. The box rows were run with
`-p "map.crop_box_m:=[-1.0, -2.0, -0.65, 3.0, 2.0, 2.0]"` (10 cm above the simulated soil).
The random view with the box is session 35's random runs with the eight scenes whose map had
confirmed a fruit on the soil (and two controls) rerun with the box (random_crop/): its poses
do not depend on the map, and in the other scenes the box takes out no reported fruit."""
import os, subprocess, sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from trialtable import files, load, paired, row  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
S35 = os.path.join(HERE, "..", "session35")
ALL, TWO = (7000, 8000, 9000), (7000, 8000)
nbv = load(files(S35, "nbv_s{seed}_scans10.json", ALL))
nbv_box = load(files(HERE, "nbv_s{seed}_crop.json", ALL))
random = load(files(S35, "random_s{seed}_scans10.json", ALL))
random_box = dict(random)
random_box.update(load([os.path.join(HERE, "random_crop", f) for f in sorted(os.listdir(os.path.join(HERE, "random_crop"))) if f.endswith(".json")]))
nbv_obs3 = load(files(HERE, "nbv_s{seed}_mo3.json", TWO))
sweep = load(files(HERE, "sweep_s{seed}_scans10.json", (7000, 9000)))

print("| scans a pose, `map.min_observations` | planner (build) | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("10, 5", "**NBV, crop box 10 cm above the soil** (fa7de41)", nbv_box)
paired("", "NBV, with the box − without, paired", nbv_box, nbv)
row("", "random view, crop box (fa7de41)", random_box)
paired("", "NBV − random, paired, both with the box", nbv_box, random_box)
row("", "fixed sweep (fa7de41, no box)", sweep)
paired("", "NBV − sweep, paired (no box)", nbv, sweep)
paired("", "NBV, box − sweep (no box), paired", nbv_box, sweep)
row("10, 3", "NBV (fa7de41, no box)", nbv_obs3)
paired("10, 3 against 10, 5", "NBV, paired (no box)", nbv_obs3, nbv)
older = subprocess.run([sys.executable, os.path.join(S35, "table.py")], capture_output=True, text=True, check=True).stdout
print("".join(older.splitlines(keepends=True)[2:]), end="")
