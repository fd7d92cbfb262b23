#!/usr/bin/env bash
# Tracking against exact ground truth (issue 8): `vgr synth` scenes, prepared with the computed motion prior,
# fitted with the default settings and with each term switched off, scored by `vgr eval` (TAP-Vid metrics,
# both query modes) beside the Lucas-Kanade baseline and the prior itself. One table row per run
# (docs/RESULTS.md). About 2 minutes per fit at 160x120 x 24 frames on the 2-core PoCL device.
# Usage: bench/track_results.sh [VGR_BINARY] [DEVICE] [OUT_DIR] [SCENES] [SEEDS] [VARIANTS]
# PREP_FLAGS (environment) are added to the prep of every scene, e.g. PREP_FLAGS="--max-colour-jump 20"
# (use another OUT_DIR: prepared scenes are kept).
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
    smooth) echo "--w-smooth 1e-3" ;;  # the smooth-trajectory term on (off by default)
    no-flow) echo "--no-flow --no-gflow" ;;
    no-arap) echo "--no-arap" ;;
    no-depth) echo "--no-depth" ;;
    no-labels) echo "--no-labels" ;;
    mask-depth) echo "" ;;  # fitted to the scene without its depth prior: the layered depth from the masks
    no-order) echo "--no-mask-depth" ;;  # the scene without its depth prior, and no layered depth either
    motion-only) echo "--no-depth --no-labels" ;;  # only the computed motion prior
    no-densify) echo "--config $OUT/no-densify.json" ;;
    neighbours) echo "--config $OUT/neighbours.json" ;;  # co-moving neighbours (the default since 2026-12-17: the same as defaults)
    depth-attached) echo "--config $OUT/depth-attached.json" ;;  # the depth loss also moves weights (before issue 8)
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}
echo '{"densify_from": 1000000}' > "$OUT/no-densify.json"
echo '{"init_neighbours": true}' > "$OUT/neighbours.json"
echo '{"depth_detached": false}' > "$OUT/depth-attached.json"
echo "| scene | seed | variant | PSNR | AJ first | delta first | OA first | AJ strided | delta strided | OA strided | median px (first) | Gaussians | fit s |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for scene in $SCENES; do
  for seed in $SEEDS; do
    base="$OUT/$scene-$seed"
    [ -d "$base-synth" ] || "$VGR" synth "$scene" -o "$base-synth" --seed "$seed" -q
    # shellcheck disable=SC2086
    [ -d "$base-scene" ] || "$VGR" prep "$base-synth" -o "$base-scene" -q ${PREP_FLAGS:-}
    if [ ! -d "$base-scene-nodepth" ]; then  # the same scene without its depth prior
      cp -r "$base-scene" "$base-scene-nodepth.tmp" && rm -rf "$base-scene-nodepth.tmp/depth"
      python3 -c "import json,sys; p=sys.argv[1]+'/scene.json'; j=json.load(open(p)); j['priors'].pop('depth',None); j['files']={k:v for k,v in j.get('files',{}).items() if not k.startswith('depth/')}; json.dump(j,open(p,'w'),indent=2)" "$base-scene-nodepth.tmp"
      mv "$base-scene-nodepth.tmp" "$base-scene-nodepth"
    fi
    for v in $VARIANTS; do
      fit="$base-$v"
      if [ ! -f "$fit/summary.json" ]; then  # fits are kept; delete eval.json to score again
        rm -rf "$fit"
        # shellcheck disable=SC2046
        scene_dir="$base-scene"
        case $v in mask-depth|no-order) scene_dir="$base-scene-nodepth" ;; esac
        "$VGR" fit "$scene_dir" -o "$fit" --device "$DEV" -q $(flags_of "$v") > /dev/null
      fi
      [ -f "$fit/eval.json" ] || "$VGR" eval "$fit" --device "$DEV" --baseline lk,prior --json "$fit/eval.json" -q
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
