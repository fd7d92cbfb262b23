#!/usr/bin/env python3
# How well dense flow and each object's own flow carry a scene's object masks from frame to frame (issue 8;
# docs/prep.md "Objects' own flow", RESULTS.md "Objects' own flow in the prior"). For every frame pair with
# at least 64 object pixels in both frames: DeepFlow over the whole frame, and DeepFlow on the object alone
# (the rule of prep::object_flows: the union of the two masks' boxes plus 0.3 of its larger side, at least
# 16 px; outside the object's own mask a grey of 0 or 255, far from its mean grey), put in on the mask. Per
# pair: the share of the mask's pixels that land on the next mask, that pass the forward-backward check
# (prep's alpha 0.01, beta 0.5) and both, the flow's mean on the mask, and the centroids' shift.
# Object ids are merged (any id > 0). Needs python3-opencv (with the contrib optflow module) and NumPy.
# Usage: bench/object_flow_check.py SCENE
import os, sys
import cv2
import numpy as np

scene = sys.argv[1]
files = sorted(os.listdir(os.path.join(scene, "frames")))
G = [cv2.cvtColor(cv2.imread(os.path.join(scene, "frames", f)), cv2.COLOR_BGR2GRAY) for f in files]
M = [cv2.imread(os.path.join(scene, "masks", f), cv2.IMREAD_UNCHANGED) > 0 for f in files]
T, (H, W) = len(G), G[0].shape
deepflow = cv2.optflow.createOptFlow_DeepFlow()


def own_flow(ga, gb, ma, mb):
    ys, xs = np.nonzero(ma | mb)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    m = max(16, int(round(0.3 * max(x1 - x0, y1 - y0))))
    x0, y0, x1, y1 = max(0, x0 - m), max(0, y0 - m), min(W, x1 + m), min(H, y1 + m)
    ca, cb = ga[y0:y1, x0:x1].copy(), gb[y0:y1, x0:x1].copy()
    sa, sb = ma[y0:y1, x0:x1], mb[y0:y1, x0:x1]
    fill = 255 if 0.5 * (ga[ma].mean() + gb[mb].mean()) < 128 else 0
    ca[~sa], cb[~sb] = fill, fill
    return deepflow.calc(ca, cb, None), (x0, y0, x1, y1)


def stats(f, b, ma, mb):
    ys, xs = np.nonzero(ma)
    d = f[ys, xs]
    tx, ty = xs + d[:, 0], ys + d[:, 1]
    xi, yi = np.clip(np.rint(tx).astype(int), 0, W - 1), np.clip(np.rint(ty).astype(int), 0, H - 1)
    land = mb[yi, xi] & (tx >= -0.5) & (tx < W - 0.5) & (ty >= -0.5) & (ty < H - 0.5)
    bb = cv2.remap(b, tx.astype(np.float32).reshape(-1, 1), ty.astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).reshape(-1, 2)
    err = ((d + bb) ** 2).sum(1)
    ok = err <= 0.01 * ((d ** 2).sum(1) + (bb ** 2).sum(1)) + 0.5
    return np.array([land.mean(), ok.mean(), (land & ok).mean()]), d.mean(0)


tot, pairs = np.zeros((2, 3)), 0
print("pair | dense: land, check, both, mean flow | own: land, check, both, mean flow | centroid shift")
for t in range(T - 1):
    ga, gb, ma, mb = G[t], G[t + 1], M[t], M[t + 1]
    if ma.sum() < 64 or mb.sum() < 64:
        continue
    F, B = deepflow.calc(ga, gb, None), deepflow.calc(gb, ga, None)
    of, (x0, y0, x1, y1) = own_flow(ga, gb, ma, mb)
    ob, (u0, v0, u1, v1) = own_flow(gb, ga, mb, ma)
    F2, B2 = F.copy(), B.copy()
    F2[y0:y1, x0:x1][ma[y0:y1, x0:x1]] = of[ma[y0:y1, x0:x1]]
    B2[v0:v1, u0:u1][mb[v0:v1, u0:u1]] = ob[mb[v0:v1, u0:u1]]
    s1, m1 = stats(F, B, ma, mb)
    s2, m2 = stats(F2, B2, ma, mb)
    c = np.array(np.nonzero(mb)).mean(1)[::-1] - np.array(np.nonzero(ma)).mean(1)[::-1]
    tot += np.array([s1, s2])
    pairs += 1
    print("%d | %.2f %.2f %.2f (%.1f, %.1f) | %.2f %.2f %.2f (%.1f, %.1f) | (%.1f, %.1f)" % (t, *s1, *m1, *s2, *m2, *c), flush=True)
print("mean over %d pairs: dense land %.3f check %.3f both %.3f; own land %.3f check %.3f both %.3f" % (pairs, *(tot[0] / pairs), *(tot[1] / pairs)))
