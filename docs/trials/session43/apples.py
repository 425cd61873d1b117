#!/usr/bin/env python3
"""Session 43: apple by apple, the fates with one detector pass against session 35's two
(NBV, ten scans, threshold 5), on the scenes both have: which apples change fate, with their
best view's visible share (`least_occlusion`: the render's occlusion of the least occluded
view) and most Lidar returns in a scan.

    python3 docs/trials/session43/apples.py
"""
import collections, glob, json, os

HERE = os.path.dirname(os.path.abspath(__file__))
def by_scene(paths):
    out = {}
    for p in paths:
        if os.path.getsize(p):
            for r in json.load(open(p))["results"]:
                out[r["seed"]] = r
    return out

one = by_scene(glob.glob(os.path.join(HERE, "nbv_s*_scans10_gs1.json")))
two = by_scene(glob.glob(os.path.join(HERE, "..", "session35", "nbv_s*_scans10.json")))
changes = collections.Counter()
for seed in sorted(set(one) & set(two)):
    for a, b in zip(one[seed]["apple_outcomes"], two[seed]["apple_outcomes"]):
        assert a["id"] == b["id"]
        if a["fate"] != b["fate"]:
            changes[(b["fate"], a["fate"])] += 1
            obs = lambda x: x["estimate"]["observations"] if x["estimate"] else 0
            print(f"scene {seed} apple {a['id']}: two passes {b['fate']} ({obs(b)} obs.) -> one pass {a['fate']} ({obs(a)} obs.); least occlusion {a['least_occlusion']:.2f}, most returns {a['max_lidar_points']}")
print({f"{k[0]} -> {k[1]}": v for k, v in changes.items()})
