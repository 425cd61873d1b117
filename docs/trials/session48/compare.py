#!/usr/bin/env python3
"""Session 48: NBV, ten scans a pose, threshold 5, with a detector trained from scratch for 12
epochs on arc and apple views with the hidden returns (`runs/ff3d_hidden_fresh.safetensors`, not
shipped), against session 35's run of the shipped detector on the same scenes and session 47's
fine-tune of the shipped detector on the same data; runs with other overrides (`_TAG` suffixes,
e.g. `_score010` for `detect.score_threshold` 0.1) are paired with the shipped detector at the
same threshold where session 47 ran it; and the apples' fates in each.

    python3 docs/trials/session48/compare.py
"""
import collections, glob, json, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
TRIALS = os.path.dirname(HERE)
sys.path.insert(0, TRIALS)
from trialtable import fates, load, paired, row  # noqa: E402

def runs(directory, tag):
    return sorted(p for p in glob.glob(os.path.join(directory, f"nbv_s*_scans10{tag}.json")) if os.path.getsize(p))

shipped_paths = runs(os.path.join(TRIALS, "session35"), "")
finetuned_paths = runs(os.path.join(TRIALS, "session47"), "_hidden_apple")
fresh_paths = runs(HERE, "_hidden_fresh")
fresh = load(fresh_paths)
shipped = {s: v for s, v in load(shipped_paths).items() if s in fresh}
finetuned = {s: v for s, v in load(finetuned_paths).items() if s in fresh}
print("| detector | planner | scenes | centre | diameter | found | FP |")
print("| --- | --- | --- | --- | --- | --- | --- |")
row("trained from scratch with hidden returns, arc + apple views", "NBV", fresh)
row("shipped (session 35)", "NBV", shipped)
row("session 47's fine-tune", "NBV", finetuned)
paired("from scratch − shipped, paired", "NBV", fresh, shipped)
paired("from scratch − session 47's fine-tune, paired", "NBV", fresh, finetuned)
for path in sorted(glob.glob(os.path.join(HERE, "nbv_s7000_scans10_hidden_fresh_*.json"))):
    tag = os.path.basename(path)[len("nbv_s7000_scans10_hidden_fresh"):-len(".json")]
    other = load(runs(HERE, "_hidden_fresh" + tag))
    if not other:
        continue
    row(f"from scratch, `{tag[1:]}`", "NBV", other)
    paired(f"from scratch `{tag[1:]}` − shipped, paired", "NBV", other, shipped)
    ship_same = load(runs(os.path.join(TRIALS, "session47"), "_shipped" + tag))
    if ship_same:
        row(f"shipped, `{tag[1:]}` (session 47)", "NBV", ship_same)
        paired(f"from scratch `{tag[1:]}` − shipped `{tag[1:]}`, paired", "NBV", other, ship_same)
    print(f"fates, from scratch `{tag[1:]}`:", fates(runs(HERE, "_hidden_fresh" + tag), set(other)))
def outcomes(paths):
    """(scene, apple id) -> fate."""
    return {(r["seed"], a["id"]): a["fate"] for p in paths for r in json.load(open(p))["results"] for a in r["apple_outcomes"]}

def apple_by_apple(label, a_paths, b_paths):
    a, b = outcomes(a_paths), outcomes(b_paths)
    common = set(a) & set(b)
    gained = collections.Counter(b[k] for k in common if a[k] == "found" and b[k] != "found")
    lost = collections.Counter(a[k] for k in common if b[k] == "found" and a[k] != "found")
    print(f"{label}: finds {sum(gained.values())} the other missed (their fate there {dict(sorted(gained.items()))}), "
          f"misses {sum(lost.values())} the other found (fate here {dict(sorted(lost.items()))})")

apple_by_apple("from scratch vs shipped", fresh_paths, shipped_paths)
apple_by_apple("from scratch vs session 47's fine-tune", fresh_paths, finetuned_paths)
# The apples none of the three detectors found, and how hidden they were at best.
runs3 = [outcomes(x) for x in (fresh_paths, shipped_paths, finetuned_paths)]
best = {(r["seed"], a["id"]): (a["least_occlusion"], a["max_lidar_points"]) for p in shipped_paths for r in json.load(open(p))["results"] for a in r["apple_outcomes"]}
common = set.intersection(*(set(o) for o in runs3))
missed_by_all = sorted(k for k in common if all(o[k] != "found" for o in runs3))
print(f"found by at least one of the three: {len(common) - len(missed_by_all)} of {len(common)}; missed by all: {len(missed_by_all)}, "
      f"of them {sum(1 for k in missed_by_all if best[k][0] >= 0.95)} at least 95 % hidden from the camera in every scan of the shipped run "
      f"and {sum(1 for k in missed_by_all if best[k][1] < 30)} with fewer than 30 Lidar returns in any scan")
print("fates, from scratch:", fates(fresh_paths, set(fresh)))
print("fates, shipped:", fates(shipped_paths, set(fresh)))
print("fates, session 47's fine-tune:", fates(finetuned_paths, set(fresh)))
