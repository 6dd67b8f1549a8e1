#!/usr/bin/env python3
# The warm-start gains of deploy/sweep/warm*.toml and combo-*.toml: a quick seeded random
# search (120 uniform draws, then 180 shrinking Gaussian steps around the best) over the six
# static gains on the `real` plant, scored by quadgain-eval (3 trajectories, noise seed 0) as
# the mean ISE ratio against SPEC 5.4's best safe static (0.095/0.143/0.179), disqualifying any
# candidate that diverges on the 80-step safety envelope. Not the suite's tuned static gains
# (the "suite" helper tunes those on 5 noise seeds); a cheap starting point for a warm start.
#   python3 deploy/sweep/quick_static_search.py   (run from the repo root after cargo build --release)
import json, random, subprocess, sys
EV='target/release/quadgain-eval'
lo=[0.5,-0.5,5,10,0.5,5]; hi=[2,-0.1,10,16,3,15]
def ev(g):
    s=','.join('%.4f'%x for x in g)
    r=subprocess.run([EV,'--gains',s,'--plant','real','--json','-'],capture_output=True,text=True)
    if r.returncode: return None
    j=json.loads(r.stdout)
    ise=[t['ise'] for t in j['trajectories']]
    return ise, j['safety']['diverged']
REF=[0.095,0.143,0.179]
def score(res):
    ise,d=res
    return sum(i/r for i,r in zip(ise,REF))/3 + (100 if d else 0)
random.seed(1)
best=[1.25,-0.3,7.5,13,1.75,10]; br=ev(best); bs=score(br)
for it in range(300):
    if it<120:
        g=[random.uniform(l,h) for l,h in zip(lo,hi)]
    else:
        g=[min(h,max(l,b+random.gauss(0,0.15*(h-l)*(0.98**(it-120))))) for b,l,h in zip(best,lo,hi)]
    r=ev(g)
    if r is None: continue
    s=score(r)
    if s<bs: best,br,bs=g,r,s; print(it,['%.3f'%x for x in best],['%.4f'%x for x in br[0]],br[1],'%.3f'%bs,flush=True)
print('BEST',best,br)
