#!/usr/bin/env python3
# How closely a Gaussian's trajectory can follow the motion prior on an object (issue 8; RESULTS.md "How far
# the trajectory basis follows the prior's own tracks"). For each track of the scene's prior (query frames
# 0, 4, 8, ...) whose query point lies on an object's mask and that is visible in at least MIN frames, the
# least-squares fit of the initialisation (docs/training.md: mean + P = 8, L = $L (default 8) basis, ridge
# 0.01 T on the coefficients but the linear term) over its visible frames only, and per track the median distance of the
# fit from the track at those frames and the median error of its one-frame steps against the track's.
# Medians over tracks are printed, and the share of `vgr eval`'s mask-adherence queries (every max(2,
# min(W, H) / 40) px inside the objects of frames 0, T/4, ...) that lie within 2 px of their object's edge
# (OpenCV's distance transform). With SYN (the `vgr synth` folder the scene was prepared from) the same
# for its exact tracks queried on objects (gt_tracks.npz), as a reference of what the basis does on motion
# it can hold. Needs python3-opencv and NumPy.
# Usage: [L=12] bench/basis_fit_check.py SCENE [SYN] [MIN=12]
import os, sys
import cv2
import numpy as np

scene = sys.argv[1]
syn = sys.argv[2] if len(sys.argv) > 2 and not sys.argv[2].isdigit() else None
MIN = int(sys.argv[-1]) if sys.argv[-1].isdigit() else 12
files = sorted(os.listdir(os.path.join(scene, "masks")))
M = [cv2.imread(os.path.join(scene, "masks", f), cv2.IMREAD_UNCHANGED) for f in files]
T, (H, W) = len(M), M[0].shape
P, L = 8, int(os.environ.get("L", "8"))


def basis(tau):
    return [tau ** (j + 1) for j in range(P)] + sum(
        [[np.cos(l * np.pi * tau), np.sin(l * np.pi * tau)] for l in range(1, L + 1)], [])


A = np.array([[1.0] + basis(t / (T - 1)) for t in range(T)])  # [T, 1 + NB]
ridge = 0.01 * T * np.eye(A.shape[1])
ridge[0, 0], ridge[1, 1] = 0.0, 1e-6


def fit_errors(track, vis):
    """track [T, 2] in pixels, vis [T] bool: (median residual, median one-frame step error, median step)."""
    Av, X = A[vis], track[vis]
    c = np.linalg.solve(Av.T @ Av + ridge, Av.T @ X)
    res = np.linalg.norm(Av @ c - X, axis=1)
    idx = np.nonzero(vis)[0]
    b = idx[1:][np.diff(idx) == 1]
    step_fit, step_tr = (A[b] - A[b - 1]) @ c, track[b] - track[b - 1]
    return np.median(res), np.median(np.linalg.norm(step_fit - step_tr, axis=1)), np.median(
        np.linalg.norm(step_tr, axis=1))


def on_object(t, xy):
    p = np.round(xy).astype(int)
    ok = (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < W) & (p[:, 1] < H)
    on = np.zeros(len(xy), bool)
    on[ok] = M[t][p[ok, 1], p[ok, 0]] > 0
    return on


def report(name, rows):
    if not rows:
        print(f"{name}: no object track visible in {MIN} or more frames")
        return
    r = np.array(rows)
    print(f"{name}: {len(r)} object tracks visible in >= {MIN} frames (median {np.median(r[:, 0]):.0f}); "
          f"median residual {np.median(r[:, 1]):.2f} px, one-frame step error {np.median(r[:, 2]):.2f} px, "
          f"step {np.median(r[:, 3]):.2f} px")


rows = []
for tq in range(0, T, 4):
    f = os.path.join(scene, "tracks", f"q{tq:05d}.npy")
    if not os.path.exists(f):
        continue
    tr = np.load(f)  # [T, N, 4]: x, y, visible, confidence
    sel = np.nonzero(on_object(tq, tr[tq, :, :2]) & (tr[tq, :, 2] > 0))[0]
    for i in sel:
        vis = tr[:, i, 2] > 0
        if vis.sum() >= MIN:
            rows.append((vis.sum(),) + fit_errors(tr[:, i, :2], vis))
report("the prior's tracks", rows)

step, near, total = max(2, min(W, H) // 40), 0, 0
for t in range(0, T, max(1, T // 4)):
    m = (M[t] > 0).astype(np.uint8)
    d = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    ys, xs = np.mgrid[step // 2:H:step, step // 2:W:step]
    inside = m[ys, xs] > 0
    near += int((d[ys, xs][inside] <= 2).sum())
    total += int(inside.sum())
if total:
    print(f"adherence queries: {total}, within 2 px of their object's edge: {near / total:.2f}")

if syn:
    g = np.load(os.path.join(syn, "gt_tracks.npz"))
    q, tracks, occ = g["query_points"], g["tracks"], g["occluded"]  # [N,3] t,y,x; [N,T,2]; [N,T]
    if "size" in g and tuple(int(v) for v in g["size"]) != (W, H):  # [2] width, height
        sys.exit(f"{syn}/gt_tracks.npz is at {tuple(g['size'])}, the scene at {(W, H)}: prepare it at the synth's size")
    rows = []
    for n in range(len(q)):
        t0 = int(q[n, 0])
        if not on_object(t0, tracks[n, t0][None])[0]:
            continue
        vis = ~occ[n].astype(bool)
        if vis.sum() >= MIN:
            rows.append((vis.sum(),) + fit_errors(tracks[n], vis))
    report("the exact tracks", rows)
