#!/usr/bin/env python3
"""Who ran on the loop's CPU while `vp-loop` was runnable but not running.

    vibroplant serve ... &                      # the server under test
    perf sched record -o sched.data -- sleep 3  # while it runs (Debian: linux-perf)
    perf sched timehist -i sched.data > timehist.txt
    scripts/loop_delays.py timehist.txt 0.1     # wake-ups delayed >= 0.1 ms

For every wake-up of `vp-loop` whose scheduling delay (wake-up to on-CPU) is at least
the threshold, sums the time each other task ran on that CPU inside the delay.
"""
import sys, re, collections
lines=open(sys.argv[1]).read().splitlines()[3:]
thr=float(sys.argv[2]) if len(sys.argv)>2 else 0.1  # ms
ev=[]
for l in lines:
    p=l.split()
    if len(p)<6: continue
    try:
        t=float(p[0]); cpu=int(p[1].strip('[]')); name=' '.join(p[2:-3]); wait,sch,run=map(float,p[-3:])
    except ValueError: continue
    ev.append((t,cpu,name,sch,run))
bycpu=collections.defaultdict(list)
for e in ev: bycpu[e[1]].append(e)
blame=collections.Counter(); n=0; total=0.0
for t,cpu,name,sch,run in ev:
    if not name.startswith('vp-loop') or sch<thr: continue
    n+=1; total+=sch
    start=t-run/1e3; d0=start-sch/1e3
    for t2,c2,name2,_,run2 in bycpu[cpu]:
        s2=t2-run2/1e3
        ov=min(t2,start)-max(s2,d0)
        if ov>0 and not name2.startswith('vp-loop'):
            blame[re.sub(r'\[.*','',name2)]+=ov*1e3
print(f"{n} loop wake-ups delayed >= {thr} ms, {total:.1f} ms in all; who ran meanwhile (ms):")
for k,v in blame.most_common(int(sys.argv[3]) if len(sys.argv)>3 else 12): print(f"  {k:28} {v:8.2f}")
