#!/usr/bin/env python3
"""Session 58: the detector retrained on today's Lidar pattern (`retrain.sh`) against the
shipped one, in the paper's protocol (one scan a pose, threshold 1, every default but
`detect.weights`), NBV on the 90 scenes of sessions 56-57; the held-out evaluation of both on
today's simulator (seeds 2000-2019 at the shipped model's colouring, 0.05); the apples' fates,
and apple by apple which of the shipped detector's misses the new one finds and the reverse.

    python3 docs/trials/session58/summary.py"""
import collections, json, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import load, outcomes, paired, row  # noqa: E402

SHIPPED = [os.path.join(TRIALS, "session56", "nbv_s7000_scans1.json")] + [os.path.join(TRIALS, "session57", f"nbv_s{s}_scans1.json") for s in (8000, 9000)]
NEW = [os.path.join(HERE, f"nbv_s{s}_scans1_p53.json") for s in (7000, 8000, 9000, 9015)]
NEW = [p for p in NEW if os.path.exists(p) and os.path.getsize(p) > 0]

for name in ("heldout_p53_shipped.json", "heldout_p53_new.json"):
    p = os.path.join(HERE, name)
    if os.path.exists(p) and os.path.getsize(p) > 0:
        e = json.load(open(p))
        q, h = e["iou_0.25"], e["iou_0.5"]
        print(f"{name}: AP@0.25 {q['ap']:.3f}, AR@0.25 {q['ar']:.3f}, AP@0.5 {h['ap']:.3f}, AR@0.5 {h['ar']:.3f}, "
              f"centre {q['centre_error_mm']:.1f} mm, diameter {q['diameter_error_mm']:.1f} mm, {q['gt']} apples")
print()

shipped, new = load(SHIPPED, "nbv"), load(NEW, "nbv")
shipped_common = {s: v for s, v in shipped.items() if s in new}
print("| one scan a pose, threshold 1, NBV | detector | scenes | centre error | diameter error | apples found | false positives per trial |")
print("| --- | --- | --- | --- | --- | --- | --- |")
pick = lambda d, lo: {s: v for s, v in d.items() if lo <= s < lo + 1000}
for label, lo in (("7000–7029", 7000), ("8000–8029", 8000), ("9000–9029", 9000)):
    if pick(new, lo):
        row(label, "retrained", pick(new, lo))
        row("", "shipped", pick(shipped_common, lo))
        paired("", "retrained − shipped, paired", pick(new, lo), pick(shipped, lo))
row(f"all {len(new)}", "**retrained**", new)
row("", "shipped", shipped_common)
paired("", "retrained − shipped, paired", new, shipped)
print()
a, b = outcomes(NEW), outcomes(SHIPPED)
b = {k: v for k, v in b.items() if k in a}
for label, o in (("retrained", a), ("shipped", b)):
    print(f"{label}: fates {dict(sorted(collections.Counter(x['fate'] for x in o.values()).items()))} over {len(o)} apples")
gained = [k for k in a if a[k]["fate"] == "found" and b[k]["fate"] != "found"]
lost = [k for k in a if a[k]["fate"] != "found" and b[k]["fate"] == "found"]
print(f"found by the retrained detector only: {len(gained)} ({dict(collections.Counter(b[k]['fate'] for k in gained))} with the shipped one)")
print(f"found by the shipped detector only: {len(lost)} ({dict(collections.Counter(a[k]['fate'] for k in lost))} with the retrained one)")
