#!/usr/bin/env python3
"""The random view with map.crop_box_m against session 35's runs without it, scene by scene
(the random view's poses do not depend on the map, so each scene is viewed the same way).

    python3 docs/trials/session36/random_crop/compare.py
"""
import glob
import json
import os

here = os.path.dirname(os.path.abspath(__file__))
old = {}
for s in (7000, 8000, 9000):
    for r in json.load(open(os.path.join(here, "..", "..", "session35", f"random_s{s}_scans10.json")))["results"]:
        old[r["seed"]] = r
print("| scene | found | false positives (of them on the soil, z < -0.65 m) | detections outside the box | centre mm | diameter mm |")
print("| --- | --- | --- | --- | --- | --- |")
for path in sorted(glob.glob(os.path.join(here, "random_crop_*.json"))):
    r = json.load(open(path))["results"][0]
    o = old[r["seed"]]
    soil = sum(f["centre"][2] < -0.65 for f in o["false_positive_fruits"])
    print(f"| {r['seed']} | {o['found']} → {r['found']} | {o['false_positives']} ({soil}) → {r['false_positives']} | {r['outside_crop_box']} | {o['centre_error_mm']:.3f} → {r['centre_error_mm']:.3f} | {o['diameter_error_mm']:.3f} → {r['diameter_error_mm']:.3f} |")
soil_all = sum(f["centre"][2] < -0.65 for r in old.values() for f in r["false_positive_fruits"])
fp_all = sum(r["false_positives"] for r in old.values())
print(f"\nsession 35's random view, 90 scenes: {fp_all} false positives, {soil_all} of them on the soil "
      f"({fp_all / 90:.2f} a trial; without the soil's {(fp_all - soil_all) / 90:.2f})")
