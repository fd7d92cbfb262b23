#!/usr/bin/env python3
# Where a fitted model's mask adherence is lost (issue 8; RESULTS.md "Objects' own flow in the prior").
# Queries as `vgr eval` makes them (every max(2, min(W, H) / 40) px inside a mask, in every T/4-th frame),
# tracked with `vgr track --details`; the pairs (query, later frame where the point is visible) split by the
# query's place (line: the mask at most 1.5 px thick around it; boundary: within 1.5 px of its edge; inner),
# the off-mask pairs' distance from the mask, the pairs read hidden on and off the object's mask (on it, the
# frame shows the point's object there), the miss rate per frame, and for the frames of --frames A:B
# the depth behind what is drawn (`behind` x the depth span, i.e. z - depth) and the share, on and off the
# mask. Needs python3-opencv and NumPy.
# Usage: bench/adherence_breakdown.py SCENE MODEL OUT_PREFIX [VGR] [--frames A:B ...] [-- TRACK_ARGS...]
import csv, os, subprocess, sys
import cv2
import numpy as np

args = sys.argv[1:]
track_args = args[args.index("--") + 1:] if "--" in args else []
args = args[:args.index("--")] if "--" in args else args
ranges = []
while "--frames" in args:
    i = args.index("--frames")
    a, b = args[i + 1].split(":")
    ranges.append((int(a), int(b)))
    del args[i:i + 2]
scene, model, out = args[:3]
vgr = args[3] if len(args) > 3 else "build/vgr"
files = sorted(os.listdir(os.path.join(scene, "masks")))
M = [cv2.imread(os.path.join(scene, "masks", f), cv2.IMREAD_UNCHANGED) for f in files]
T, (H, W) = len(M), M[0].shape
step, qs = max(2, min(W, H) // 40), max(1, T // 4)
Q = [(t, x, y) for t in range(0, T, qs) for y in range(step // 2, H, step) for x in range(step // 2, W, step) if M[t][y, x] > 0]
with open(out + "_q.csv", "w") as f:
    f.write("t,x,y\n" + "".join("%d,%d,%d\n" % q for q in Q))
subprocess.run([vgr, "track", model, "--queries", out + "_q.csv", "-o", out + "_t.csv", "--details", out + "_why.csv", "-q"] + track_args, check=True)
tr, why = {}, {}
for r in csv.DictReader(open(out + "_t.csv")):
    tr.setdefault(int(r["query"]), []).append((int(r["t"]), float(r["x"]), float(r["y"]), int(r["occluded"])))
for r in csv.DictReader(open(out + "_why.csv")):
    why[(int(r["query"]), int(r["t"]))] = (float(r["z"]) - float(r["depth"]), float(r["share"]))
inside = [cv2.distanceTransform((m > 0).astype(np.uint8), cv2.DIST_L2, 3) for m in M]
outside = [cv2.distanceTransform((m == 0).astype(np.uint8), cv2.DIST_L2, 3) for m in M]
cats, off, frame, hidden = {}, [], np.zeros((T, 2)), [0, 0]
near = {rg: ([], []) for rg in ranges}
for i, (tq, x, y) in enumerate(Q):
    k, d = M[tq][y, x], inside[tq]
    cat = "line" if d[max(0, y - 3):y + 4, max(0, x - 3):x + 4].max() <= 1.5 else ("boundary" if d[y, x] <= 1.5 else "inner")
    c = cats.setdefault(cat, [0, 0, 0])
    c[0] += 1
    for t, px, py, occ in tr[i]:
        fx, fy = int(np.floor(px + 0.5)), int(np.floor(py + 0.5))
        seen = 0 <= fx < W and 0 <= fy < H
        on = seen and M[t][fy, fx] == k
        for (a, b), (ons, offs) in near.items():
            if a <= t <= b and t > tq and seen:
                (ons if on else offs).append(why[(i, t)])
        if t > tq and occ and seen:
            hidden[0 if on else 1] += 1  # read hidden where the frame shows the point's object, or elsewhere
        if t <= tq or occ:
            continue
        c[1] += 1
        c[2] += on
        frame[t] += (1, on)
        if not on and seen:
            off.append(outside[t][fy, fx])
n, hit = sum(c[1] for c in cats.values()), sum(c[2] for c in cats.values())
print("adherence %.4f over %d pairs" % (hit / n, n))
print("read hidden: %d pairs on the object's mask, %d off it" % tuple(hidden))
for k, c in cats.items():
    print("%-8s queries %d pairs %d rate %.3f" % (k, c[0], c[1], c[2] / max(1, c[1])))
off = np.array(off)
if len(off):
    print("off-mask distance median %.2f px; <= 1 px %.2f, > 8 px %.2f" % (np.median(off), (off <= 1).mean(), (off > 8).mean()))
print("miss rate per frame: " + " ".join("%d:%.2f" % (t, 1 - frame[t, 1] / frame[t, 0]) for t in range(T) if frame[t, 0] > 0))
for (a, b), (ons, offs) in near.items():
    for name, v in (("on the mask", ons), ("off the mask", offs)):
        if v:
            v = np.array(v)
            print("frames %d-%d, %s (%d, in view, hidden or not): behind median %.3f, share median %.2f" % (a, b, name, len(v), np.median(v[:, 0]), np.median(v[:, 1])))
