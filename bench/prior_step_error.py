#!/usr/bin/env python3
# How far a scene's computed tracks are off the exact motion d frames after their query frame, per object
# (issue 8; docs/prep.md, "TV-L1 on moving objects"). SCENE: a `vgr prep` folder of a `vgr synth` clip (its
# masks give each query point's object); EXACT: `vgr synth NAME --seed S --exact-prior GRID -o EXACT` with
# prep's --grid, so that its BootsTAPIR tracks start at the same grid points.
# Usage: bench/prior_step_error.py SCENE EXACT [D ...]   (default D: 1 2 3)
import glob, os, sys
import numpy as np
from PIL import Image

scene, exact = sys.argv[1], sys.argv[2]
steps = [int(a) for a in sys.argv[3:]] or [1, 2, 3]
tr = {int(os.path.basename(f)[1:6]): np.load(f) for f in sorted(glob.glob(scene + "/tracks/q*.npy"))}
masks = [np.array(Image.open(f)) for f in sorted(glob.glob(scene + "/masks/*.png"))]
T, N = len(masks), next(iter(tr.values())).shape[1]
H, W = masks[0].shape
for obj in sorted(set(np.unique(masks[0])) | set(np.unique(masks[-1]))):
    for d in steps:
        errs, lost, total = [], 0, 0
        for q, a in tr.items():
            if q + d >= T:
                continue
            ex = np.load(f"{exact}/bootstapir/{q}_{q + d}.npy")
            xi = np.clip(np.round(a[q, :, 0]).astype(int), 0, W - 1)
            yi = np.clip(np.round(a[q, :, 1]).astype(int), 0, H - 1)
            for p in np.nonzero((a[q, :, 2] > 0.5) & (masks[q][yi, xi] == obj))[0]:
                total += 1
                if a[q + d, p, 2] > 0.5:
                    errs.append(np.hypot(a[q + d, p, 0] - ex[p, 0], a[q + d, p, 1] - ex[p, 1]))
                else:
                    lost += 1
        if total and errs:
            e = np.array(errs)
            print(f"object {obj} +{d}: kept {1 - lost / total:.2f}, error median {np.median(e):.2f} px, "
                  f"< 1 px {np.mean(e < 1):.2f}, > 3 px {np.mean(e > 3):.2f}")
