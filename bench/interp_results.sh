#!/usr/bin/env bash
# Frame interpolation against the true in-between frames (issue 9): a `vgr synth` clip rendered at twice its
# frame rate (--substeps 2), prepared from every other frame, fitted at the normal rate, rendered at every
# half frame (`vgr render --times 0:T-1:0.5`), and scored against the true frames: PSNR of the in-between
# frames beside the blend of the model's two neighbouring frames, on whole frames and where the true
# neighbours differ by more than 0.1 (what moves), and PSNR of the fitted frames. One table row per run
# (docs/RESULTS.md "Frame interpolation"). Needs python3-numpy and python3-pil (Debian) for the scoring.
# Variants: defaults, smooth (--w-smooth 1e-3), hold (init_depth_hold), smooth-hold (both), l8, l12 and l16 (the
# trajectories' Fourier terms, --L 8 / 12 / 16).
# Usage: bench/interp_results.sh [VGR_BINARY] [OUT_DIR] [SCENES] [VARIANTS] [SIZE] [FRAMES] [ITERS]
set -euo pipefail
VGR=${1:-build/vgr}
OUT=${2:-out/interp-results}
SCENES=${3:-"layers cross pan"}
VARIANTS=${4:-"defaults smooth hold"}
SIZE=${5:-96x72}
T=${6:-12}
ITERS=${7:-1500}
mkdir -p "$OUT"
echo '{"init_depth_hold": true}' > "$OUT/hold.json"
flags_of() {
  case $1 in
    defaults) echo "" ;;
    smooth) echo "--w-smooth 1e-3" ;;
    hold) echo "--config $OUT/hold.json" ;;
    smooth-hold) echo "--w-smooth 1e-3 --config $OUT/hold.json" ;;
    l8) echo "--L 8" ;;
    l12) echo "--L 12" ;;
    l16) echo "--L 16" ;;
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}
echo "| scene | variant | in-between, moving px | blend, moving px | in-between, whole | blend, whole | fitted frames | fit s |"
echo "|---|---|---|---|---|---|---|---|"
for scene in $SCENES; do
  base="$OUT/$scene"
  [ -d "$base-synth" ] || "$VGR" synth "$scene" -o "$base-synth" --size "$SIZE" --frames "$T" --substeps 2 --seed 4 -q
  [ -d "$base-scene" ] || "$VGR" prep "$base-synth" -o "$base-scene" --frames "0:$(( (T - 1) * 2 )):2" -q
  for w in $VARIANTS; do
    fit="$base-fit-$w"
    rm -rf "$fit" "$fit-render"
    start=$(date +%s.%N)
    # shellcheck disable=SC2046
    "$VGR" fit "$base-scene" -o "$fit" --iters "$ITERS" $(flags_of "$w") -q >/dev/null
    secs=$(echo "$(date +%s.%N) - $start" | bc)
    "$VGR" render "$fit" -o "$fit-render" --format npy --times "0:$((T - 1)):0.5" -q
    python3 - "$base-synth/images" "$fit-render" "$T" "$scene" "$w" "$secs" <<'PY'
import sys, numpy as np
from PIL import Image
truth_dir, render_dir, T, scene, w, secs = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5], float(sys.argv[6])
g = lambda i: np.asarray(Image.open(f"{truth_dir}/{i:05d}.png").convert("RGB"), np.float32) / 255
m = lambda i: np.load(f"{render_dir}/{i:05d}.npy")
ps = lambda a, b, where: 10 * np.log10(1 / np.mean(((a - b) ** 2)[where]))
acc = np.zeros(5)
for t in range(T - 1):
    g0, gm, g1 = g(2 * t), g(2 * t + 1), g(2 * t + 2)
    a, mid, b = m(2 * t), m(2 * t + 1), m(2 * t + 2)
    moving = (np.abs(g0 - g1) > 0.1).any(-1)
    whole = np.ones_like(moving)
    acc += [ps(mid, gm, moving), ps((a + b) / 2, gm, moving), ps(mid, gm, whole), ps((a + b) / 2, gm, whole), ps(a, g0, whole)]
acc /= T - 1
print(f"| {scene} | {w} | {acc[0]:.2f} | {acc[1]:.2f} | {acc[2]:.2f} | {acc[3]:.2f} | {acc[4]:.2f} | {secs:.0f} |")
PY
  done
done
