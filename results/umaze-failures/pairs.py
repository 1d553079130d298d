#!/usr/bin/env python3
"""How often a training row's goal lies d cells (geodesic) from its window's first state, for the
paper's relabelling (half psi(s_(t+k)), k uniform in 1..h, half a uniform dataset state), on
data/maze2d-umaze.hdf5. Episode cuts: D4RL's timeouts only (an approximation of the authors'
segmentation, which cuts more). Needs h5py and numpy."""
import sys
import h5py, numpy as np
GEO = {(1,1):0,(1,2):1,(1,3):2,(2,3):3,(3,3):4,(3,2):5,(3,1):6}
ORDER = [(1,1),(1,2),(1,3),(2,3),(3,3),(3,2),(3,1)]   # a path: geodesic = index difference
f = h5py.File(sys.argv[1] if len(sys.argv) > 1 else "data/maze2d-umaze.hdf5")
xy = f["observations"][:, :2]; ends = np.flatnonzero(f["timeouts"][:])
idx = np.array([ORDER.index((int(round(x)), int(round(y)))) if (int(round(x)), int(round(y))) in GEO else -1 for x, y in xy])
rng = np.random.default_rng(0); h = 64; n = 400000
seg_end = np.searchsorted(ends, np.arange(len(xy)))       # index of each row's timeout
last = np.where(seg_end < len(ends), ends[np.minimum(seg_end, len(ends) - 1)], len(xy) - 1)
t = rng.integers(0, len(xy) - h - 1, n); ok = t + h <= last[t]; t = t[ok]
k = rng.integers(1, h + 1, len(t))
inw = np.abs(idx[t] - idx[t + k]); rnd = np.abs(idx[t] - idx[rng.integers(0, len(xy), len(t))])
good = (idx[t] >= 0) & (idx[t + k] >= 0)
inw = inw[good]; rnd = rnd[good]
print("d  in-window share  random share  rows in-window among rows at d (50/50 mix)")
for d in range(7):
    a = np.mean(inw == d); b = np.mean(rnd == d)
    print(f"{d}  {a:15.3f}  {b:12.3f}  {a / (a + b) if a + b else float('nan'):.3f}")
