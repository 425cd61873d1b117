#!/usr/bin/env python3
"""Session 47: NBV, ten scans a pose, threshold 5, with the detector fine-tuned on arc and apple
views with the hidden returns (`runs/ff3d_hidden_apple.safetensors`, not shipped) against
session 35's run of the shipped detector on the same scenes, the same model with
`detect.score_threshold` 0.1 (`_score010`), the shipped detector at 0.1 (`shipped_score010`); and
the apples' fates in each.

    python3 docs/trials/session47/compare.py
"""
import glob, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from trialtable import fates, load, paired, row  # noqa: E402

tuned = sorted(p for p in glob.glob(os.path.join(HERE, "nbv_s*_scans10_hidden_apple.json")) if os.path.getsize(p))
shipped = sorted(glob.glob(os.path.join(HERE, "..", "session35", "nbv_s*_scans10.json")))
a = load(tuned)
b = {s: v for s, v in load(shipped).items() if s in a}
print("| detector | planner | scenes | centre | diameter | found | FP |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("fine-tuned with hidden returns, arc + apple views", "NBV", a)
row("shipped (session 35)", "NBV", b)
paired("fine-tuned − shipped, paired", "NBV", a, b)
low = sorted(p for p in glob.glob(os.path.join(HERE, "nbv_s*_scans10_hidden_apple_score010.json")) if os.path.getsize(p))
c = load(low)
if c:
    row("the same, `detect.score_threshold` 0.1", "NBV", c)
    paired("the same at 0.1 − shipped, paired", "NBV", c, b)
ship_low = sorted(p for p in glob.glob(os.path.join(HERE, "nbv_s*_scans10_shipped_score010.json")) if os.path.getsize(p))
d = load(ship_low)
if d:
    row("shipped, `detect.score_threshold` 0.1", "NBV", d)
    paired("shipped at 0.1 − shipped, paired", "NBV", d, b)
    if c:
        paired("fine-tuned at 0.1 − shipped at 0.1, paired", "NBV", c, d)
print("fates, fine-tuned:", fates(tuned, set(a)))
if d:
    print("fates, shipped at 0.1:", fates(ship_low, set(d)))
if c:
    print("fates, fine-tuned at 0.1:", fates(low, set(c)))
print("fates, shipped:", fates(shipped, set(a)))
