#!/usr/bin/env bash
# README command 1: installs the dependencies, builds, and runs the main job on the default input with the
# default device ($VGR_DEVICE or auto). Until `vgr fit` lands this lists the devices and benchmarks the
# splatting engine on a random scene.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
BUILD_TYPE=Release scripts/build.sh
build/vgr devices
if build/vgr bench splat --help >/dev/null 2>&1; then
  mkdir -p out
  build/vgr bench splat --size 256x256 --gaussians 10000 --json out/bench-splat.json
fi
