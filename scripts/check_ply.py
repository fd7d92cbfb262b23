#!/usr/bin/env python3
# Owns: an outside check of `vgr export` files — reads each PLY with the PyPI `plyfile` package (what the
# Inria 3DGS code uses), checks the standard 3DGS layout and values, and prints what a viewer will see.
# Usage: scripts/check_ply.py FILE.ply [FILE.ply ...]   (pip install plyfile numpy); exit 1 on a problem.
import sys

import numpy as np
from plyfile import PlyData

STANDARD = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
            "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
C0 = 0.28209479177387814


def problems_of(ply):
    if ply.header.splitlines()[1] != "format binary_little_endian 1.0":
        yield "not binary_little_endian 1.0"
    if [e.name for e in ply.elements] != ["vertex"]:
        yield "elements are %s, not one vertex element" % [e.name for e in ply.elements]
        return
    v = ply["vertex"]
    names = [p.name for p in v.properties]
    if names != STANDARD:
        yield "properties are %s" % names
        return
    if any(v[n].dtype != np.float32 for n in names):
        yield "not every property is float32"
    values = np.stack([v[n] for n in names], axis=1)
    if not np.isfinite(values).all():
        yield "non-finite values"
    rot = values[:, 13:17].astype(np.float64)
    if len(rot) and np.abs(np.linalg.norm(rot, axis=1) - 1).max() > 1e-5:
        yield "rotations are not unit quaternions"


def summary(path, v):
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1)
    colour = 0.5 + C0 * np.stack([v["f_dc_0"], v["f_dc_1"], v["f_dc_2"]], axis=1)
    opacity = 1 / (1 + np.exp(-v["opacity"].astype(np.float64)))
    scale = np.exp(np.stack([v["scale_0"], v["scale_1"], v["scale_2"]], axis=1).astype(np.float64))
    if len(xyz) == 0:
        return "%s: 0 Gaussians" % path
    return ("%s: %d Gaussians; box min %s max %s; colour %.3f..%.3f; opacity %.3f..%.3f; scale %.3g..%.3g"
            % (path, len(xyz), np.round(xyz.min(0), 3), np.round(xyz.max(0), 3), colour.min(), colour.max(),
               opacity.min(), opacity.max(), scale.min(), scale.max()))


def main(paths):
    if not paths:
        print("usage: check_ply.py FILE.ply [FILE.ply ...]", file=sys.stderr)
        return 2
    failed = False
    for path in paths:
        ply = PlyData.read(path)
        found = list(problems_of(ply))
        for p in found:
            print("%s: %s" % (path, p), file=sys.stderr)
        failed = failed or bool(found)
        if not found:
            print(summary(path, ply["vertex"]))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
