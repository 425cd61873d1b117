#!/usr/bin/env python3
"""Session 46: NBV with the camera images through JPEG at quality 95 (`topics.image_transport:
compressed`) against session 35's run on the raw renders, ten scans a pose, threshold 5, the
scenes both have; and the apples' fates in each.

    python3 docs/trials/session46/compare.py
"""
import glob, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from trialtable import fates, load, paired, row  # noqa: E402

jpeg = sorted(p for p in glob.glob(os.path.join(HERE, "nbv_s*_scans10_jpeg.json")) if os.path.getsize(p))
raw = [os.path.join(HERE, "..", "session35", "nbv_s7000_scans10.json")]
a, b = load(jpeg), load(raw)
b = {s: v for s, v in b.items() if s in a}
print("| images | planner | scenes | centre | diameter | found | FP |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("JPEG at 95 (`topics.image_transport` compressed)", "NBV", a)
row("raw (session 35)", "NBV", b)
paired("JPEG − raw, paired", "NBV", a, b)

print("fates, JPEG:", fates(jpeg, set(a)))
print("fates, raw:", fates(raw, set(a)))
