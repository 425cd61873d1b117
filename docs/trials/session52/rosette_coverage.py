#!/usr/bin/env python3
# Session 52: python3 docs/trials/session52/rosette_coverage.py (numpy). Session 53 added the
# rates its runs used, 98.7025 (its scene file), today's default.
# Independent check of the rosette's single-scan coverage: directions of one scan (the
# formula in src/sim/sensors.rs), then the share of probe directions within 30 deg of the axis
# that have no ray within 1.5 deg (an apple 0.75 m away is 2.3-3.6 deg in angular radius).
import numpy as np
n=140000; r=np.tan(np.radians(70)/2)
def dirs(f1,f2,phase):
    s=(np.arange(n)+0.5)/n+phase
    a=2*np.pi*f1*s; b=2*np.pi*f2*s
    y=0.5*r*(np.cos(a)+np.cos(b)); z=0.5*r*(np.sin(a)+np.sin(b))
    v=np.stack([np.ones(n),y,z],1); return v/np.linalg.norm(v,axis=1,keepdims=True)
rng=np.random.default_rng(0)
# probes uniform in the 30 deg cone
u=rng.random(3000); th=np.arccos(1-u*(1-np.cos(np.radians(30)))); ph=rng.random(3000)*2*np.pi
p=np.stack([np.cos(th),np.sin(th)*np.cos(ph),np.sin(th)*np.sin(ph)],1)
for name,(f1,f2) in {"before session 53":(97.618034,-61.0),"61*phi":(61*1.6180339887,-61.0),"98.7025 (default since session 53)":(98.7025,-61.0)}.items():
    for scans in (1,3,10):
        v=np.concatenate([dirs(f1,f2,k*0.6180339887) for k in range(scans)])
        best=np.zeros(len(p))
        for i in range(0,len(v),20000):
            best=np.maximum(best,(p@v[i:i+20000].T).max(1))
        gap=np.degrees(np.arccos(np.clip(best,-1,1)))
        print(name,scans,"scans: share of probes with no ray within 1.5 deg %.3f, within 2 deg %.3f"%((gap>1.5).mean(),(gap>2).mean()))
