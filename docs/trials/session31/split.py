"""Splits an `ff3d dataset --apple-views` set into its arc views and its apple views:
DIR_arc and DIR_apple, each an index.json over links to DIR's scans (no copies)."""
import json, os, sys

for d in sys.argv[1:]:
    meta = json.load(open(os.path.join(d, "index.json")))
    for kind in ("arc", "apple"):
        out = f"{d.rstrip('/')}_{kind}"
        os.makedirs(out, exist_ok=True)
        link = os.path.join(out, "scans")
        if not os.path.exists(link):
            os.symlink(os.path.abspath(os.path.join(d, "scans")), link)
        sub = dict(meta, scans=[s for s in meta["scans"] if s.get("kind") == kind])
        json.dump(sub, open(os.path.join(out, "index.json"), "w"), indent=1)
        print(out, len(sub["scans"]), "scans")
