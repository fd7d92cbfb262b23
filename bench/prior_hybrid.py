#!/usr/bin/env python3
# Which part of the computed motion prior costs the fit its tracking (issue 8; docs/RESULTS.md, "Positions
# or coverage"): writes a copy of a prepared scene whose tracks mix the computed prior with the exact one.
# SCENE: `vgr prep` of a `vgr synth` clip (the computed prior); EXACT: `vgr prep` of the same clip written
# with `vgr synth --exact-prior GRID` (GRID = prep's --grid, so both start at the same grid points).
# MODE positions: the exact positions, the computed visibility and confidence (the computed coverage made
# exact); visibility: the computed positions, visible only where the exact prior also is (the computed
# prior's false visibility removed). The copy's scene.json checksums are rewritten for the new tracks.
# Usage: bench/prior_hybrid.py SCENE EXACT OUT positions|visibility
import glob, json, os, shutil, sys, zlib
import numpy as np

scene, exact, out, mode = sys.argv[1:5]
if mode not in ("positions", "visibility"):
    sys.exit("MODE must be positions or visibility")
if os.path.exists(out):
    sys.exit(f"{out} exists")
shutil.copytree(scene, out)
meta = json.load(open(os.path.join(out, "scene.json")))
for f in sorted(glob.glob(os.path.join(out, "tracks", "q*.npy"))):
    c = np.load(f)
    e = np.load(os.path.join(exact, "tracks", os.path.basename(f)))
    if c.shape != e.shape:
        sys.exit(f"{os.path.basename(f)}: shapes {c.shape} and {e.shape} differ (another --grid?)")
    if mode == "positions":
        c[..., 0:2] = e[..., 0:2]
    else:
        vis = (c[..., 2] > 0.5) & (e[..., 2] > 0.5)
        c[..., 2] = vis
        c[..., 3] *= vis
    np.save(f, c.astype(np.float32))
    rel = os.path.relpath(f, out)
    if rel in meta.get("files", {}):
        meta["files"][rel] = "%08x" % (zlib.crc32(open(f, "rb").read()) & 0xFFFFFFFF)
json.dump(meta, open(os.path.join(out, "scene.json"), "w"), indent=2)
