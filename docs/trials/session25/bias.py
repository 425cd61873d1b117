"""Signed errors of the trusted sphere fits in trial JSONs (`ff3d trial --json`), by the fit's
best visible share: is the fitted diameter biased, and is the centre biased along the view?

    python3 docs/trials/session25/bias.py RUN.json [RUN.json ...]

"along" is the centre error along the mean direction from the trial's cameras to the apple
(positive: farther from the cameras); "signed diameter" is fitted minus true. Means ± standard
errors over the found apples whose map fruit is a trusted fit.
"""
import json
import math
import statistics as st
import sys


def mean_se(xs):
    return st.mean(xs), (st.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else float("nan"))


def fitted_apples(path):
    rows = []
    for trial in json.load(open(path))["results"]:
        cameras = trial["camera_path"]
        for apple in trial["apple_outcomes"]:
            est = apple.get("estimate")
            if apple["fate"] != "found" or not est or not est["sphere_fit"]:
                continue
            c = apple["centre"]
            view = [0.0, 0.0, 0.0]
            for cam in cameras:
                v = [a - b for a, b in zip(c, cam)]
                n = math.sqrt(sum(x * x for x in v))
                view = [a + x / n for a, x in zip(view, v)]
            n = math.sqrt(sum(x * x for x in view))
            err = [a - b for a, b in zip(est["centre"], c)]
            along = sum(e * u / n for e, u in zip(err, view))
            rows.append((est["best_visible"], 1e3 * along, 1e3 * (est["diameter"] - apple["diameter"])))
    return rows


for path in sys.argv[1:]:
    rows = fitted_apples(path)
    print(f"== {path}: {len(rows)} trusted fits")
    for lo, hi in ((0.5, 0.7), (0.7, 0.85), (0.85, 1.01)):
        sel = [r for r in rows if lo <= r[0] < hi]
        if len(sel) < 3:
            continue
        along, signed = mean_se([r[1] for r in sel]), mean_se([r[2] for r in sel])
        absolute = st.mean(abs(r[2]) for r in sel)
        print(f"  visible [{lo:.2f}, {min(hi, 1.0):.2f}): {len(sel):4} fits  along {along[0]:+.2f} ± {along[1]:.2f} mm"
              f"  signed diameter {signed[0]:+.2f} ± {signed[1]:.2f} mm  absolute {absolute:.2f} mm")
