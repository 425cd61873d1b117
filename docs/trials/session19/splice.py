#!/usr/bin/env python3
"""splice.py BASE.json OUT.json ONE.json...: BASE's per-trial results with the trials of the
single-trial runs ONE.json (`ff3d trial --trials 1 --seed S`) put in place of the same seed and
planner. A trial depends only on its seed, so this equals the full run of the newer build when
the other trials are unchanged by it. The per-planner means are dropped (pair.py and summ.py
read the per-trial results)."""
import json, sys
base = json.load(open(sys.argv[1]))
spliced = []
for path in sys.argv[3:]:
    for new in json.load(open(path))["results"]:
        i = next(k for k, r in enumerate(base["results"]) if r["seed"] == new["seed"] and r["planner"] == new["planner"])
        new["trial"] = base["results"][i]["trial"]
        base["results"][i] = new
        spliced.append(new["seed"])
base.pop("mean", None)
base["spliced_seeds"] = spliced
json.dump(base, open(sys.argv[2], "w"), indent=1)
print(f"{sys.argv[2]}: seeds {spliced} from {len(sys.argv) - 3} runs")
