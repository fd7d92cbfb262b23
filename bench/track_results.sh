#!/usr/bin/env bash
# Tracking against exact ground truth (issue 8): `vgr synth` scenes, prepared with the computed motion prior,
# fitted with the default settings and with each term switched off, scored by `vgr eval` (TAP-Vid metrics,
# both query modes) beside the Lucas-Kanade baseline and the prior itself. One table row per run
# (docs/RESULTS.md). About 2 minutes per fit at 160x120 x 24 frames on the 2-core PoCL device.
# Usage: bench/track_results.sh [VGR_BINARY] [DEVICE] [OUT_DIR] [SCENES] [SEEDS] [VARIANTS]
set -euo pipefail
VGR=${1:-build/vgr}
DEV=${2:-pocl}
OUT=${3:-out/track-results}
SCENES=${4:-layers}
SEEDS=${5:-1}
VARIANTS=${6:-"defaults no-gflow no-flow no-arap no-depth motion-only"}
mkdir -p "$OUT"
flags_of() {
  case $1 in
    defaults) echo "" ;;
    no-gflow) echo "--no-gflow" ;;
    no-flow) echo "--no-flow --no-gflow" ;;
    no-arap) echo "--no-arap" ;;
    no-depth) echo "--no-depth" ;;
    motion-only) echo "--no-depth --no-labels" ;;  # only the computed motion prior
    no-densify) echo "--config $OUT/no-densify.json" ;;
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}
echo '{"densify_from": 1000000}' > "$OUT/no-densify.json"
echo "| scene | seed | variant | PSNR | AJ first | delta first | OA first | AJ strided | delta strided | OA strided | median px (first) | Gaussians | fit s |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for scene in $SCENES; do
  for seed in $SEEDS; do
    base="$OUT/$scene-$seed"
    [ -d "$base-synth" ] || "$VGR" synth "$scene" -o "$base-synth" --seed "$seed" -q
    [ -d "$base-scene" ] || "$VGR" prep "$base-synth" -o "$base-scene" -q
    for v in $VARIANTS; do
      fit="$base-$v"
      if [ ! -f "$fit/eval.json" ]; then
        rm -rf "$fit"
        # shellcheck disable=SC2046
        "$VGR" fit "$base-scene" -o "$fit" --device "$DEV" -q $(flags_of "$v") > /dev/null
        "$VGR" eval "$fit" --device "$DEV" --baseline lk,prior --json "$fit/eval.json" -q
      fi
      python3 - "$fit" "$scene" "$seed" "$v" <<'PY'
import json, sys
d, scene, seed, v = sys.argv[1:]
e = json.load(open(d + "/eval.json")); s = json.load(open(d + "/summary.json"))
tr = e["tracking"]
def row(name, who, psnr, g, secs):
    f, st = tr["first"][who], tr["strided"][who]
    print(f"| {scene} | {seed} | {name} | {psnr} | {f['aj']:.3f} | {f['delta_avg']:.3f} | {f['oa']:.3f} | {st['aj']:.3f} | "
          f"{st['delta_avg']:.3f} | {st['oa']:.3f} | {f['median_error']:.2f} | {g} | {secs} |", flush=True)
row(v, "model", f"{e['image']['psnr']:.2f}", s["gaussians"], f"{s['seconds']:.0f}")
if v == "defaults":
    row("(Lucas-Kanade)", "lk", "", "", "")
    row("(the prior)", "prior", "", "", "")
PY
    done
  done
done
