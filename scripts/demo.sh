#!/usr/bin/env bash
# README command 1: installs the dependencies, builds, and runs the main job on the default input with the
# default device ($VGR_DEVICE or auto): fits 30 frames of vtest.avi (Debian's opencv-doc) at 384x288 into
# out/vtest (the scene, the model, log.jsonl, loss.png, summary.json).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
build/vgr devices
VIDEO=/usr/share/doc/opencv-doc/examples/data/vtest.avi
rm -rf out/vtest
mkdir -p out
build/vgr fit "$VIDEO" -o out/vtest --frames 0:29 --size 384x288 "$@"
echo "demo: wrote out/vtest (summary.json, loss.png, render_mid.png, model/)"
