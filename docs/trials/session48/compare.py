#!/usr/bin/env python3
"""Session 48: NBV, ten scans a pose, threshold 5, with a detector trained from scratch for 12
epochs on arc and apple views with the hidden returns (`runs/ff3d_hidden_fresh.safetensors`, not
shipped), against session 35's run of the shipped detector on the same scenes and session 47's
fine-tune of the shipped detector on the same data; runs with other overrides (`_TAG` suffixes,
e.g. `_score010` for `detect.score_threshold` 0.1) are paired with the shipped detector at the
same threshold where session 47 ran it; and the apples' fates in each.

    python3 docs/trials/session48/compare.py
"""
import glob, os, sys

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
print("fates, from scratch:", fates(fresh_paths, set(fresh)))
print("fates, shipped:", fates(shipped_paths, set(fresh)))
print("fates, session 47's fine-tune:", fates(finetuned_paths, set(fresh)))
