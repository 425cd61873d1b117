"""Session 51's runs with nbv.current_view_in_frame against session 35's default runs, scene by scene."""
import json
base = {r['seed']: r for r in json.load(open('docs/trials/session35/nbv_s7000_scans10.json'))['results']}
runs = [r for s in (7000, 7015) for r in json.load(open(f'docs/trials/session51/nbv_inframe_s{s}_scans10.json'))['results']]
same_path = sum(r['camera_path'] == base[r['seed']]['camera_path'] for r in runs)
keys = ['found', 'centre_error_mm', 'diameter_error_mm', 'false_positives']
same = sum(all(r[k] == base[r['seed']][k] for k in keys) for r in runs)
print(f"{len(runs)} scenes: the same camera path in {same_path}, the same figures in {same}")
for k in keys:
    a = sum(r[k] for r in runs) / len(runs); b = sum(base[r['seed']][k] for r in runs) / len(runs)
    print(f"  {k}: {a:.4f} against {b:.4f}")
