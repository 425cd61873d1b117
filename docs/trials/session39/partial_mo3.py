# Threshold 3 against 5 on the seed-9000 scenes the stopped run finished (per-trial stderr lines;
# run from the repo root): python3 docs/trials/session39/partial_mo3.py
import re, json, math
rows={}
for f in ['docs/trials/session39/nbv_s9000_mo3_partial.log']:
    for l in open(f):
        m=re.search(r'seed (\d+)\) nbv: centre ([\d.]+) mm, diameter ([\d.]+) mm, found (\d+)/(\d+), (\d+) false',l)
        if m: rows[int(m[1])]=(float(m[2]),float(m[3]),int(m[4])/int(m[5])*100,int(m[6]))
base={r['seed']:(r['centre_error_mm'],r['diameter_error_mm'],r['found_fraction']*100,r['false_positives']) for r in json.load(open('docs/trials/session35/nbv_s9000_scans10.json'))['results']}
def ms(x):
    m=sum(x)/len(x); return m, math.sqrt(sum((v-m)**2 for v in x)/(len(x)-1)/len(x))
k=sorted(rows)
for i,name in enumerate(['centre','diameter','found','fp']):
    a=[rows[s][i] for s in k]; d=[rows[s][i]-base[s][i] for s in k]
    print(name, len(k), "mo3 %.2f ± %.2f"%ms(a), "mo5 %.2f"%ms([base[s][i] for s in k])[0], "diff %+.2f ± %.2f"%ms(d))
