#!/usr/bin/env python3
"""Per start cell: episodes, arrivals, mean score, mean arrival step (umaze single-task)."""
import json, sys, collections
GEO = {(1,1):0,(1,2):1,(1,3):2,(2,3):3,(3,3):4,(3,2):5,(3,1):6}
for path in sys.argv[1:]:
    for r in json.load(open(path)):
        by = collections.defaultdict(list)
        for s, g, a, sc in zip(r["starts"], r["goals"], r["arrivals"], r["scores"]):
            cell = (round(s[0]), round(s[1]))
            d = GEO.get(cell, -1) if r["protocol"] == "single-task" else None
            by[d].append((a, sc))
        print(f"{path} {r['protocol']} v={r['target_v']} every={r['replan_every']} K={r['candidates']}: {r['mean']:.1f} ± {r['stderr']:.1f}")
        if r["protocol"] != "single-task":
            continue
        for d in sorted(by):
            xs = by[d]; arr = [a for a, _ in xs if a is not None]
            print(f"  geodesic {d}: {len(xs):2d} episodes, arrived {len(arr):2d}, mean arrival {sum(arr)/max(1,len(arr)):5.0f}, mean score {sum(s for _, s in xs)/len(xs):6.1f}")
