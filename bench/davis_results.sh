#!/usr/bin/env bash
# Real clips without track ground truth (issue 8): the DAVIS clips of ../shared/data/davis at 427x240 (their
# ground-truth masks become label priors) and 30 frames of vtest.avi at 384x288, each prepared with the
# computed motion prior and fitted with the defaults; `vgr eval` reports PSNR, label IoU and mask adherence
# (for the model, the Lucas-Kanade baseline and the prior). One table row per clip (docs/RESULTS.md).
# Usage: bench/davis_results.sh [VGR_BINARY] [DEVICE] [OUT_DIR] [CLIPS]
# PREP_FLAGS and FIT_FLAGS (environment) are added to every prep / fit, e.g. PREP_FLAGS="--flow tvl1"
# FIT_FLAGS="--config neighbours.json" (use another OUT_DIR: prepared scenes and fits are kept).
set -euo pipefail
# shellcheck disable=SC2086
VGR=${1:-build/vgr}
DEV=${2:-pocl}
OUT=${3:-out/davis-results}
CLIPS=${4:-"kite-surf libby blackswan car-shadow vtest"}
DAVIS=../shared/data/davis
VTEST=/usr/share/doc/opencv-doc/examples/data/vtest.avi
mkdir -p "$OUT"
echo "| clip | size x frames | PSNR | SSIM | label IoU | mask adherence (model / LK / prior) | Gaussians | fit s |"
echo "|---|---|---|---|---|---|---|---|"
for clip in $CLIPS; do
  scene="$OUT/$clip-scene"
  if [ "$clip" = vtest ]; then
    [ -f "$VTEST" ] || continue
    [ -d "$scene" ] || "$VGR" prep "$VTEST" -o "$scene" --frames 0:29 --size 384x288 -q ${PREP_FLAGS:-}
  else
    [ -d "$DAVIS/$clip" ] || continue
    [ -d "$scene" ] || "$VGR" prep "$DAVIS/$clip" -o "$scene" --size 427x240 -q ${PREP_FLAGS:-}
  fi
  fit="$OUT/$clip-fit"
  [ -f "$fit/summary.json" ] || { rm -rf "$fit"; "$VGR" fit "$scene" -o "$fit" --device "$DEV" -q ${FIT_FLAGS:-} > /dev/null; }
  [ -f "$fit/eval.json" ] || "$VGR" eval "$fit" --device "$DEV" --baseline lk,prior --json "$fit/eval.json" -q
  python3 - "$fit" "$clip" <<'PY'
import json, sys
d, clip = sys.argv[1:]
e = json.load(open(d + "/eval.json")); s = json.load(open(d + "/summary.json"))
iou = f"{e['labels']['iou']:.3f}" if "labels" in e else "—"
ma = e.get("mask_adherence")
mas = f"{ma['model']:.3f} / {ma.get('lk', float('nan')):.3f} / {ma.get('prior', float('nan')):.3f}" if ma else "—"
print(f"| {clip} | {s['width']}x{s['height']} x {s['frames']} | {e['image']['psnr']:.2f} | {e['image']['ssim']:.4f} | {iou} | {mas} | "
      f"{s['gaussians']} | {s['seconds']:.0f} |", flush=True)
PY
done
