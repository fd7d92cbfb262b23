#!/usr/bin/env python3
# How much of the exact motion the computed prior covers (issue 8; docs/RESULTS.md, "Positions or
# coverage"): of the (query point, frame) pairs the exact prior sees visible, the share the computed tracks
# miss (ended or marked occluded), and of those the share that follow a true occlusion between the query
# frame and that frame (a chained track cannot come back; the rest are tracks ended while their point was
# in view). SCENE and EXACT as in bench/prior_hybrid.py.
# Usage: bench/prior_coverage.py SCENE EXACT
import glob, os, sys
import numpy as np

scene, exact = sys.argv[1:3]
seen = missed = after_occlusion = 0
for f in sorted(glob.glob(os.path.join(scene, "tracks", "q*.npy"))):
    q = int(os.path.basename(f)[1:6])
    c = np.load(f)[..., 2] > 0.5
    e = np.load(os.path.join(exact, "tracks", os.path.basename(f)))[..., 2] > 0.5
    for t in range(c.shape[0]):
        if t == q:
            continue
        lo, hi = min(q, t), max(q, t)
        hidden_between = ~e[lo:hi + 1].all(axis=0)
        miss = e[t] & ~c[t]
        seen += int(e[t].sum())
        missed += int(miss.sum())
        after_occlusion += int((miss & hidden_between).sum())
print(f"{scene}: exact visible pairs {seen}, missed by the computed prior {missed / max(seen, 1):.3f}, "
      f"of which after a true occlusion {after_occlusion / max(missed, 1):.3f}")
