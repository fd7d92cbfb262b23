#!/usr/bin/env bash
# Device and host memory of a fit's state (vgr bench step's synthetic scene: frames, depth, a mask, features,
# the computed-style tracks with prep's default query frames) against frames, feature channels and
# Gaussians, and the issue-10 case: 100 frames at 854x480 with 64 feature channels. Prints one table row per
# run and the fitted bytes per Gaussian and per frame-pixel (docs/RESULTS.md). On PoCL device buffers are
# host memory too, so host_peak includes them. Usage: bench/memory_results.sh [VGR_BINARY] [DEVICE] [OUT_DIR]
set -euo pipefail
VGR=${1:-build/vgr}
DEV=${2:-pocl}
OUT=${3:-out/memory-results}
mkdir -p "$OUT"
run() {  # name flags...
  local name=$1; shift
  "$VGR" bench step --device "$DEV" --repeats 1 --warmup 1 --no-stages "$@" --json "$OUT/$name.json" > /dev/null
}
run f25-d0-g100k --size 427x240 --frames 25 --features 0 --gaussians 100000
run f50-d0-g100k --size 427x240 --frames 50 --features 0 --gaussians 100000
run f100-d0-g100k --size 427x240 --frames 100 --features 0 --gaussians 100000
run f50-d64-g100k --size 427x240 --frames 50 --features 64 --gaussians 100000
run f100-d64-g100k --size 427x240 --frames 100 --features 64 --gaussians 100000
run f50-d0-g200k --size 427x240 --frames 50 --features 0 --gaussians 200000
run issue10 --size 854x480 --frames 100 --features 64 --gaussians 200000
python3 - "$OUT" <<'PY'
import json, sys, os
d = sys.argv[1]
J = {n[:-5]: json.load(open(os.path.join(d, n))) for n in sorted(os.listdir(d)) if n.endswith('.json')}
print("| run | size | frames | features | Gaussians | device MiB | host peak MiB |")
print("|---|---|---|---|---|---|---|")
for n, j in J.items():
    print(f"| {n} | {j['width']}x{j['height']} | {j['frames']} | {j['features']} | {j['gaussians']} | "
          f"{j['device_bytes'] / 2**20:.0f} | {j['host_peak_bytes'] / 2**20:.0f} |")
px = 427 * 240
b = lambda n: J[n]['device_bytes']
print(f"bytes per frame-pixel, no features (25 -> 100 frames): {(b('f100-d0-g100k') - b('f25-d0-g100k')) / (75 * px):.1f}")
print(f"bytes per frame-pixel, 64 features (50 -> 100 frames): {(b('f100-d64-g100k') - b('f50-d64-g100k')) / (50 * px):.1f}")
print(f"bytes per Gaussian (100k -> 200k, 50 frames): {(b('f50-d0-g200k') - b('f50-d0-g100k')) / 100000:.0f}")
PY
