#!/usr/bin/env python3
"""Found and false positives at several confirmation thresholds, from trial JSONs run at
the lowest of them: an apple counts as found at threshold k when its map fruit was detected
in at least k scans, a false positive when an unmatched fruit was. The views and the fits'
neighbours are those of the run's own threshold, so the higher rows are close to, not the
same as, runs made at those thresholds.

    python3 thresholds.py RUN.json [RUN.json ...]
"""
import json
import sys

runs = [json.load(open(p)) for p in sys.argv[1:]]
apples = scenes = 0
found_obs, fp_obs, fates = [], [], {}
for run in runs:
    for r in run["results"]:
        scenes += 1
        apples += r["apples"]
        for a in r["apple_outcomes"]:
            fates[a["fate"]] = fates.get(a["fate"], 0) + 1
            if a["fate"] == "found":
                found_obs.append(a["estimate"]["observations"])
        fp_obs += [f["observations"] for f in r["false_positive_fruits"]]
low = min(found_obs + fp_obs)
print(f"{scenes} scenes, {apples} apples; fates at the run's threshold: {fates}")
print("| map.min_observations | apples found | false positives per trial |")
print("| --- | --- | --- |")
for k in range(low, 8):
    found = sum(o >= k for o in found_obs)
    fps = sum(o >= k for o in fp_obs)
    print(f"| {k} | {found} ({100 * found / apples:.1f} %) | {fps / scenes:.2f} |")
