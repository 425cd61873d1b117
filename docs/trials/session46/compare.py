#!/usr/bin/env python3
"""Session 46: NBV with the camera images through JPEG at quality 95 (`topics.image_transport:
compressed`) against the raw renders, ten scans a pose, threshold 5: the raw run of this
session (same machine and build) and session 35's (the same code for a simulated trial); and
the apples' fates in each.

    python3 docs/trials/session46/compare.py
"""
import glob, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from trialtable import fates, load, paired, row  # noqa: E402

def runs(kind):
    return sorted(p for p in glob.glob(os.path.join(HERE, f"nbv_s*_scans10_{kind}.json")) if os.path.getsize(p))

jpeg, raw = runs("jpeg"), runs("raw")
raw35 = [os.path.join(HERE, "..", "session35", "nbv_s7000_scans10.json")]
a = load(jpeg)
b = {s: v for s, v in load(raw).items() if s in a}
c = {s: v for s, v in load(raw35).items() if s in a}
print("| images | planner | scenes | centre | diameter | found | FP |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("JPEG at 95 (`topics.image_transport` compressed)", "NBV", a)
if b:
    row("raw (this session)", "NBV", b)
row("raw (session 35)", "NBV", c)
if b:
    paired("JPEG − raw (this session), paired", "NBV", a, b)
    paired("raw: this session − session 35, paired", "NBV", b, c)
paired("JPEG − raw (session 35), paired", "NBV", a, c)
print("fates, JPEG:", fates(jpeg, set(a)))
if b:
    print("fates, raw (this session):", fates(raw, set(b)))
print("fates, raw (session 35):", fates(raw35, set(a)))
