#!/usr/bin/env bash
# Fits the two reference clips of issue 5 on one device with the default settings and with each prior's
# loss switched off, and prints one table row per run (docs/RESULTS.md). Long: about 5-7 minutes per run on
# the 2-core PoCL device. Usage: bench/fit_results.sh [VGR_BINARY] [DEVICE] [OUT_DIR]
set -euo pipefail
VGR=${1:-build/vgr}
DEV=${2:-pocl}
OUT=${3:-out/fit-results}
VTEST=/usr/share/doc/opencv-doc/examples/data/vtest.avi
KITE=../shared/data/davis/kite-surf
mkdir -p "$OUT"
[ -d "$OUT/scene-vtest" ] || "$VGR" prep "$VTEST" -o "$OUT/scene-vtest" --frames 0:29 --size 384x288 -q
if [ -d "$KITE" ]; then [ -d "$OUT/scene-kite" ] || "$VGR" prep "$KITE" -o "$OUT/scene-kite" --size 427x240 -q; fi
run() {  # name scene flags...
  local name=$1 scene=$2; shift 2
  rm -rf "$OUT/$name"
  "$VGR" fit "$OUT/$scene" -o "$OUT/$name" --device "$DEV" -q "$@" > /dev/null
  python3 - "$OUT/$name/summary.json" "$name" "$*" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | {sys.argv[3] or 'defaults'} | {s['psnr']:.2f} | {s['ssim']:.4f} | {s['seconds']:.0f} | {s['gaussians']} |", flush=True)
PY
}
echo "| run | flags | PSNR dB | SSIM | seconds | Gaussians |"
echo "|---|---|---|---|---|---|"
for clip in vtest kite; do
  [ -d "$OUT/scene-$clip" ] || continue
  run "$clip-all" "scene-$clip"
  run "$clip-no-flow" "scene-$clip" --no-flow
  run "$clip-no-arap" "scene-$clip" --no-arap
  # No depth prior exists for these clips (no neural estimator here), so --no-depth changes nothing.
done
