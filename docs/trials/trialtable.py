"""What the sessions' table.py scripts share: loading trial JSONs by scene and printing the
README's table rows (mean ± standard error over the scenes, and paired differences)."""
import collections, glob, json, math, os

FIGURES = ("centre_error_mm", "diameter_error_mm", "found_fraction", "false_positives")

def load(paths, planner=None):
    """Per scene seed: the four figures (found in %); of one planner's results when a file
    holds several."""
    out = {}
    for path in paths:
        for r in json.load(open(path))["results"]:
            if planner is not None and r["planner"] != planner:
                continue
            # A trial that found no apple has no errors (null): NaN, left out of the means.
            f = [float("nan") if r[k] is None else r[k] for k in FIGURES]
            f[2] *= 100
            out[r["seed"]] = f
    return out

def mean_se(xs):
    xs = [x for x in xs if x == x]
    if len(xs) < 2:
        return (xs[0] if xs else float("nan")), float("nan")
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs))

def row(label, planner, scenes):
    cells = []
    for k, unit in enumerate((" mm", " mm", " %", "")):
        m, se = mean_se([v[k] for v in scenes.values()])
        cells.append(f"{m:.2f}" if k == 3 else f"{m:.1f} ± {se:.1f}{unit}" if k == 2 else f"{m:.2f} ± {se:.2f}{unit}")
    print(f"| {label} | {planner} | {len(scenes)} | " + " | ".join(cells) + " |")

def paired(label, planner, a, b):
    common = sorted(set(a) & set(b))
    cells = []
    for k, unit in enumerate((" mm", " mm", " points", "")):
        d = [a[t][k] - b[t][k] for t in common]
        m, se = mean_se(d)
        better = sum(1 for x in d if (x > 0 if k == 2 else x < 0))
        figure = f"{m:+.1f} ± {se:.1f}{unit}" if k == 2 else f"{m:+.2f} ± {se:.2f}{unit}"
        cells.append(figure + (f" ({better} of {len(common)})" if k == 0 else ""))
    print(f"| {label} | {planner} | {len(common)} | " + " | ".join(cells) + " |")

def files(directory, pattern, seeds):
    return [os.path.join(directory, pattern.format(seed=s)) for s in seeds]

def fates(paths, seeds):
    """The apples' fates (found, unconfirmed, ...) counted over the given scenes of the runs."""
    c = collections.Counter()
    for p in paths:
        for r in json.load(open(p))["results"]:
            if r["seed"] in seeds:
                c.update(x["fate"] for x in r["apple_outcomes"])
    return dict(sorted(c.items()))

def outcomes(paths, seeds=None):
    """Per (scene seed, apple id): the apple's outcome in the runs, of the given scenes or all."""
    out = {}
    for path in paths:
        for r in json.load(open(path))["results"]:
            if seeds is None or r["seed"] in seeds:
                for a in r["apple_outcomes"]:
                    out[(r["seed"], a["id"])] = a
    return out

def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")

def finished_runs(*patterns):
    """The trial JSONs under docs/trials matching the patterns, sorted. A run still going has
    written nothing yet (the JSON comes at the end): left out."""
    here = os.path.dirname(os.path.abspath(__file__))
    return sorted(p for pattern in patterns for p in glob.glob(os.path.join(here, pattern)) if os.path.getsize(p) > 0)
