#!/usr/bin/env python3
"""The README's two tables of the trials, from the trial JSONs in the repo.

    python3 docs/trials/table.py

This is the one script the README names; each session that adds runs edits it (git log keeps
what every session printed). Sessions 34-38 kept a snapshot each in their folders, and session
39's was this file at docs/trials/session39/table.py (`git show 93d22f6:docs/trials/session39/table.py`).

Table 2 is the current code only: session 35's (9a81765), which session 36's build (fa7de41),
session 37's and session 38's (4b72886) run unchanged unless `map.crop_box_m` is set or
`detect.accumulate_scans` is above 1 (session 38: scene 7000 came out as session 37's run). Its rows pool runs of sessions
35, 36 and 37 (session 37 reran seed 8000's ten-scan sweep and, of the rows still on session
33's build, the five-scan NBV on seeds 7000 and 8000; `run.sh`). Session 37 ran on a 2-core AMD EPYC
VM, sessions 35 and 36 on another machine: the same scene's trial with the same code is not
bit-identical across them (scene 7000's second view 4 nm apart), so a paired row that spans
them carries that noise too. Session 38 (the same AMD EPYC machine as 37) added one run: NBV
with `detect.accumulate_scans` 5 and `map.min_observations` 2 on seeds 7000 and 8000, paired against
session 35's run of every scan alone. Session 39 (the same machine) added seed 9000 to the
five-scan NBV (`run.sh`), so that row and the two pairs on it are 90 scenes, and NBV with
each pose's ten scans detected together (`detect.accumulate_scans` 10, `map.min_observations`
2 of the three windows) on seeds 7000 and 8000, and session 38's five-scan windows on seed 9000
(two lanes of 15 scenes, 9000 and 9015), so that row is 90 scenes. Session 40 (a fresh 2-core
machine; its threshold-3 run on seed 9000 repeated session 39's stopped run's 24 scenes figure
for figure) added seed 9000 to the threshold-3 row, so it is 90 scenes, and NBV with twenty scans
a pose on scenes 7000-7020 and 8000-8020. Session 41 (the same machine as 40) ran the other 48
twenty-scan NBV scenes (7021-7029, 8021-8029, 9000-9029), so that row is 90 scenes, and the random
view with twenty scans on scenes 7000-7014 and 8000-8014 (`docs/trials/session41/run.sh`; it
was cut off in those, and session 42 ran the chunks it had not written again, `rerun.sh`).
Session 43 (another machine; the trials' code as session 35's but for the detector input's grid
filter, which simulated clouds never reach) ran NBV with one detector pass a scan
(`detect.grid_shifts` 1) on seeds 7000 and 8000 (`docs/trials/session43/run.sh`), paired with
session 35's runs of the default two passes.

Session 52 (a 2-core AMD EPYC VM) moved the random view to the planner's limits (1.0-1.3 m
from the canopy centre, within the height bounds; it stood 0.5-0.85 m away before) and reran it
with ten scans on scenes 7000-7029 and 8000-8029 (`docs/trials/session52/run.sh`; its
seed-9000 lanes were stopped to leave the machine to CI and run again after it, 90 scenes), paired with session 35's NBV runs (the NBV code path is
unchanged); the earlier random rows are labelled with the old distance. It also ran NBV with
the simulated Lidar's rosette at prism rates far from a simple fraction (`lidar.rosette_turns`
61·phi, `docs/trials/session52/rosette.sh`): ten scans on 7000-7029, one scan on 7000-7029,
and one scan with the rates then the default (near 8/5) on 7000-7029 (the current build's figure for the paper's
protocol), and random and sweep with one scan.

Session 53 (the same kind of VM) moved the rosette's default to [98.7025, -61], the rates of
session 52's 61·phi runs (its scene file differs from the new default in no field), and ran
the random view with ten scans on 7000-7029 and random and sweep with one scan on 7000-7029
(`docs/trials/session53/run.sh`); with session 52's NBV runs on those rates they make the
first block. This machine does not reproduce session 52's or session 35's runs bit for bit
(scene 7000: the second view 2 nm from session 35's, 20 um from session 52's; the scene's
errors 0.03-0.45 mm apart), so the block's paired rows carry that noise. Session 54 (the same
kind of VM, the build of 46c9cbe) added NBV and the random view with ten scans on 8000-8029
(`docs/trials/session54/run.sh`), so the block's ten-scan rows are 60 scenes (its one-scan rows
stay 7000-7029). Session 55 (the same kind of VM) moved `refine.min_visible` from 0.3 to 0.15
and ran NBV and the random view with ten scans at 0.15 (`-p refine.min_visible:=0.15` on the
build of 3b3f73d, the code of the new default) on 7000-7019 and 8000-8029
(`docs/trials/session55/run.sh`; NBV on 8000-8019 is session 54's run of it): the first block,
paired with the block after it, the same simulator at 0.3, whose one-scan rows are the paper's
protocol at 0.3. Session 56 (the same kind of VM, the build of 783a4ff; product code as
2956c8f) ran the ten-scan rows' last scenes at 0.15, NBV and random on 7020-7029, so they are
60 scenes, the one-scan rows (the paper's protocol) at every default, 7000-7029, and NBV and
random on fresh scenes from 9000 (`docs/trials/session56/run.sh`, as far as the session got). Every row after those is the rosette before (near 8/5).

The second table holds the older builds' rows the README's bullets still cite."""
import os, sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from trialtable import files, load, paired, row  # noqa: E402

TRIALS = os.path.dirname(os.path.abspath(__file__))
S33, S34, S35, S36, S37, S38, S39, S40, S41, S42, S43 = (os.path.join(TRIALS, f"session{n}") for n in range(33, 44))
S52, S53, S54, S55, S56, S57 = (os.path.join(TRIALS, f"session{n}") for n in (52, 53, 54, 55, 56, 57))
ALL, TWO = (7000, 8000, 9000), (7000, 8000)

ten = {
    "nbv": load(files(S35, "nbv_s{seed}_scans10.json", ALL)),
    "random": load(files(S35, "random_s{seed}_scans10.json", ALL)),
    "random_limits": load(files(S52, "random_s{seed}_scans10.json", (7000, 8000, 9000, 9015))),
    "sweep": load(files(S36, "sweep_s{seed}_scans10.json", (7000, 9000)) + files(S37, "sweep_s{seed}_scans10.json", (8000,))),
    "nbv_box": load(files(S36, "nbv_s{seed}_crop.json", ALL)),
    "nbv_obs3": load(files(S36, "nbv_s{seed}_mo3.json", TWO) + files(S40, "nbv_s{seed}_mo3.json", (9000, 9015))),
}
# The random view's poses do not depend on the map: with the box only the scenes whose map had
# a fruit outside it change, and those (and two controls) were rerun (session 36).
crop = os.path.join(S36, "random_crop")
ten["random_box"] = dict(ten["random"])
ten["random_box"].update(load([os.path.join(crop, f) for f in sorted(os.listdir(crop)) if f.endswith(".json")]))
five = {"nbv": load(files(S37, "nbv_s{seed}_scans5.json", TWO) + files(S39, "nbv_s{seed}_scans5.json", (9000,)))}
ten["nbv_acc5"] = load(files(S38, "nbv_s{seed}_acc5_mo2.json", TWO) + files(S39, "nbv_s{seed}_acc5_mo2.json", (9000, 9015)))
ten["nbv_acc10"] = load(files(S39, "nbv_s{seed}_acc10_mo2.json", TWO))
ten["nbv_gs1"] = load(files(S43, "nbv_s{seed}_scans10_gs1.json", (7000, 7008, 7015, 7023, 8000, 8008, 8015, 8023)))
twenty = {
    "nbv": load(files(S40, "nbv_s{seed}_scans20_mo5.json", (7000, 8000, 7015, 8015)) + files(S41, "nbv_s{seed}_scans20_mo5.json", (7021, 8021, 9000, 9008, 9015, 9023))),
    "random": load(files(S41, "random_s{seed}_scans20_mo5.json", (7000, 7008, 7011, 8000, 8008))),  # scenes 7000-7014, 8000-8014
}
twenty["nbv_on_random"] = {seed: v for seed, v in twenty["nbv"].items() if seed in twenty["random"]}
one = {
    "nbv": load([os.path.join(S52, "nbv_s7000_scans1.json")]),
}
for planner in ("random", "sweep"):
    one[planner] = load([os.path.join(S52, "random_sweep_s7000_scans1.json")], planner)
old = {
    "nbv10": load(files(S34, "nbv_s{seed}_scans10.json", TWO) + [os.path.join(S33, "nbv_s9000_scans10_obs5_confnb.json")]),
    "random10": load(files(S34, "random_s{seed}_scans10.json", ALL)),
    "nbv5": load(files(S33, "nbv_s{seed}_confnb.json", ALL)),
    "sweep5": load(files(S33, "sweep_s{seed}_confnb.json", TWO)),
}

# The rosette near phi (the default since session 53).
phi = {
    "nbv": load(files(S52, "nbv_s{seed}_scans10_golden.json", (7000, 7015)) + files(S54, "nbv_s{seed}_scans10.json", (8000, 8010, 8015, 8020, 8025))),
    "random": load(files(S53, "random_s{seed}_scans10.json", (7000, 7015, 7023, 7027)) + files(S54, "random_s{seed}_scans10.json", (8000, 8005, 8010, 8015, 8020, 8025))),
    "nbv1": load([os.path.join(S52, "nbv_s7000_scans1_golden.json")]),
}
for planner in ("random", "sweep"):
    phi[planner + "1"] = load([os.path.join(S53, "random_sweep_s7000_scans1.json")], planner)
# `refine.min_visible` 0.15 (the default since session 55): NBV on 8000-8019 from session 54,
# 7020-7029 from session 56, the rest from session 55; the one-scan rows session 56's.
MV15_SEEDS = (7000, 7005, 7010, 7015, 8000, 8005, 8010, 8015, 8020, 8025)
mv15 = {
    "nbv": load(files(S54, "nbv_s{seed}_scans10_min_visible15.json", (8000, 8010, 8015)) + files(S55, "nbv_s{seed}_scans10_min_visible15.json", (7000, 7005, 7010, 7015, 8020, 8025))
                + files(S56, "nbv_s{seed}_scans10_min_visible15.json", (7020, 7025))),
    "random": load(files(S55, "random_s{seed}_scans10_min_visible15.json", MV15_SEEDS) + files(S56, "random_s{seed}_scans10_min_visible15.json", (7020, 7025))),
    "nbv1": load([os.path.join(S56, "nbv_s7000_scans1.json")] + files(S57, "nbv_s{seed}_scans1.json", (8000, 9000))),
}
# One scan a pose: 7000-7029 from session 56 (the random view and the sweep in one file),
# 8000-8029 and 9000-9029 from session 57 (a file a planner).
for planner in ("random", "sweep"):
    mv15[planner + "1"] = load([os.path.join(S56, "random_sweep_s7000_scans1.json")] + files(S57, planner + "_s{seed}_scans1.json", (8000, 9000)), planner)
# Fresh scenes (never run on the new scan pattern; 0.15 was chosen on 8000-8019): 9000-9019 from
# session 56, 9020-9029 from session 57.
for planner in ("nbv", "random"):
    mv15[planner + "_fresh"] = load(files(S56, planner + "_s{seed}_scans10_min_visible15.json", (9000, 9005, 9010, 9015))
                                    + files(S57, planner + "_s{seed}_scans10_min_visible15.json", (9020, 9025)))

HEAD = ("| scans a pose, `map.min_observations` | planner | scenes | centre error | diameter error | apples found | false positives per trial |\n"
        "| --- | --- | --- | --- | --- | --- | --- |")
def one_scan_block(label, nbv_label, nbv, random, sweep):
    """NBV, the random view and the sweep with one scan a pose, and NBV's lead on each."""
    row(label, nbv_label, nbv)
    row("", "random view (the planner's limits)", random)
    paired("", "NBV − random, paired", nbv, random)
    row("", "fixed sweep", sweep)
    paired("", "NBV − sweep, paired", nbv, sweep)

print(HEAD)
row("10, 5", "**NBV**", mv15["nbv"])
row("", "random view (the planner's limits)", mv15["random"])
paired("", "NBV − random, paired", mv15["nbv"], mv15["random"])
paired("", "NBV, against `refine.min_visible` 0.3, paired", mv15["nbv"], phi["nbv"])
paired("", "random view, against 0.3, paired", mv15["random"], phi["random"])
row("10, 5, fresh scenes (9000–)", "NBV", mv15["nbv_fresh"])
row("", "random view (the planner's limits)", mv15["random_fresh"])
paired("", "NBV − random, paired", mv15["nbv_fresh"], mv15["random_fresh"])
one_scan_block("1, 1 (the paper's protocol, every default)", "**NBV**", mv15["nbv1"], mv15["random1"], mv15["sweep1"])
paired("", "NBV, against 0.3, paired", mv15["nbv1"], phi["nbv1"])
paired("", "random view, against 0.3, paired", mv15["random1"], phi["random1"])
paired("", "fixed sweep, against 0.3, paired", mv15["sweep1"], phi["sweep1"])
print("| **`refine.min_visible` 0.3 (the default through session 54)** | | | | | | |")
row("10, 5", "**NBV**", phi["nbv"])
row("", "random view (the planner's limits)", phi["random"])
paired("", "NBV − random, paired", phi["nbv"], phi["random"])
paired("", "NBV, against the rosette before (near 8/5), paired", phi["nbv"], ten["nbv"])
paired("", "random view, against the rosette before, paired", phi["random"], ten["random_limits"])
one_scan_block("1, 1 (the paper's protocol, every default of session 54)", "NBV", phi["nbv1"], phi["random1"], phi["sweep1"])
paired("", "NBV, against the rosette before, paired", phi["nbv1"], one["nbv"])
print("| **the rosette before session 53 (prism rates near 8/5)** | | | | | | |")
row("10, 5", "**NBV**", ten["nbv"])
row("", "NBV, the random view's scenes", {k: ten["nbv"][k] for k in ten["random_limits"]})
row("", "random view (the planner's limits, 1.0–1.3 m; session 52)", ten["random_limits"])
paired("", "NBV − random, paired", ten["nbv"], ten["random_limits"])
row("", "random view, 0.5–0.85 m (through session 51)", ten["random"])
paired("", "NBV − random at 0.5–0.85 m, paired", ten["nbv"], ten["random"])
paired("", "random view, 1.0–1.3 m − 0.5–0.85 m, paired", ten["random_limits"], ten["random"])
row("", "fixed sweep", ten["sweep"])
paired("", "NBV − sweep, paired", ten["nbv"], ten["sweep"])
row("10, 5, crop box", "**NBV**", ten["nbv_box"])
paired("", "NBV, with the box − without, paired", ten["nbv_box"], ten["nbv"])
row("", "random view, 0.5–0.85 m", ten["random_box"])
paired("", "NBV − random at 0.5–0.85 m, paired, both with the box", ten["nbv_box"], ten["random_box"])
row("10, 3", "NBV", ten["nbv_obs3"])
paired("10, 3 against 10, 5", "NBV, paired", ten["nbv_obs3"], ten["nbv"])
row("5, 3", "NBV", five["nbv"])
paired("10, 5 against 5, 3", "NBV, paired", ten["nbv"], five["nbv"])
row("10, 2, `detect.accumulate_scans` 5", "NBV", ten["nbv_acc5"])
paired("the same against 10, 5", "NBV, paired", ten["nbv_acc5"], ten["nbv"])
paired("the same against 10, 3", "NBV, paired", ten["nbv_acc5"], ten["nbv_obs3"])
row("10, 2, `detect.accumulate_scans` 10", "NBV", ten["nbv_acc10"])
paired("the same against 10, 5", "NBV, paired", ten["nbv_acc10"], ten["nbv"])
paired("the same against accumulate 5", "NBV, paired", ten["nbv_acc10"], ten["nbv_acc5"])
row("10, 5, one detector pass (`detect.grid_shifts` 1)", "NBV", ten["nbv_gs1"])
paired("the same against two passes (the default)", "NBV, paired", ten["nbv_gs1"], ten["nbv"])
row("20, 5", "**NBV**", twenty["nbv"])
row("", "NBV, the random view's scenes (7000–7014, 8000–8014)", twenty["nbv_on_random"])
row("", "random view, 0.5–0.85 m (the same scenes)", twenty["random"])
paired("", "NBV − random at 0.5–0.85 m, paired", twenty["nbv"], twenty["random"])
paired("", "ten scans: NBV − random at 0.5–0.85 m on the same scenes, paired", ten["nbv"], {k: ten["random"][k] for k in twenty["random"]})
paired("20, 5 against 10, 5", "NBV, paired", twenty["nbv"], ten["nbv"])
paired("", "random view at 0.5–0.85 m, paired", twenty["random"], ten["random"])
paired("20, 5 against 10, 3", "NBV, paired", twenty["nbv"], ten["nbv_obs3"])
one_scan_block("1, 1 (the paper's protocol, every default but the rosette)", "NBV", one["nbv"], one["random"], one["sweep"])
print("| | the paper's targets | | ≤ 4 mm | ≤ 2 mm | ≥ 95 % | |")

print()
print(HEAD.replace("| planner |", "| planner (build) |"))
row("10, 5", "NBV (session 33's build, d0b4d8f)", old["nbv10"])
paired("", "NBV, current − d0b4d8f, paired", ten["nbv"], old["nbv10"])
row("", "random view (d0b4d8f)", old["random10"])
paired("", "NBV − random, paired (d0b4d8f)", old["nbv10"], old["random10"])
paired("", "random view, current − d0b4d8f, paired (the same views in every scene)", ten["random"], old["random10"])
row("5, 3", "NBV (d0b4d8f)", old["nbv5"])
paired("", "NBV, current − d0b4d8f, paired", five["nbv"], old["nbv5"])
row("", "fixed sweep (d0b4d8f)", old["sweep5"])
paired("", "NBV − sweep, paired (d0b4d8f)", old["nbv5"], old["sweep5"])
# Rows whose runs predate docs/trials/session33 (figures from the README of their session).
print("""| 5, 3 | random view (session 27's build; session 28) | 90 | 4.55 ± 0.23 mm | 3.08 ± 0.17 mm | 83.2 ± 1.4 % | 0.60 |
| | NBV − random, paired (session 27's build) | 90 | −1.07 ± 0.24 mm (65 of 90) | −0.49 ± 0.17 mm | +5.9 ± 1.4 points | −0.48 |
| 1, 1 (the paper's protocol, every default) | NBV / random view / fixed sweep (session 27's build) | 30 (7000) | 4.52 / 6.03 / 6.07 mm | 3.50 / 4.39 / 4.40 mm | 82.6 / 77.4 / 80.0 % | 0.47 / 1.40 / 0.87 |
| 5, 3 | `true_view`: the best views by the scene's true geometry, an upper bound for any planner (session 27's build; session 30) | 90 | 2.89 ± 0.16 mm | 2.48 ± 0.14 mm | 90.5 ± 1.0 % | 0.22 |""")
