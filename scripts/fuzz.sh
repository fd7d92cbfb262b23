#!/usr/bin/env bash
# Owns: the bounded fuzz run of vgr's file readers (docs/reliability.md): builds the libFuzzer targets of
# tests/fuzz with clang (-DVGR_FUZZ=ON, into build-fuzz/) and runs each for SECONDS (default 30) on its
# seed corpus (tests/fuzz/corpus/<target>, read only) plus a working corpus kept in
# build-fuzz/corpus/<target> between runs (FUZZ_WORK=DIR puts it elsewhere, e.g. a fresh folder in CI). A crash, hang, sanitizer report, invariant break or an exception
# other than InputError stops that target; its input is saved as build-fuzz/findings/<target>-crash-...
# (reproduce: build-fuzz/tests/fuzz/fuzz_<target> FILE; inputs under 8 KB are also printed in base64, for
# a CI log) and the script exits non-zero after the others ran.
# Usage: scripts/fuzz.sh [SECONDS]; FUZZ_TARGETS="npy model" picks targets; JOBS the build parallelism.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS="${1:-30}"
TARGETS="${FUZZ_TARGETS:-npy npz model checkpoint scene}"
BUILD="${FUZZ_BUILD_DIR:-build-fuzz}"
JOBS="${JOBS:-$(nproc)}"
scripts/install-deps.sh --fuzz
start=$(date +%s)
CC=clang CXX=clang++ cmake -S . -B "$BUILD" -G Ninja -DVGR_FUZZ=ON -DVGR_BUILD_TESTS=OFF \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build "$BUILD" -j "$JOBS" --target fuzzers
built=$(date +%s)
echo "fuzz: built in $((built - start)) s"

# The readers write nothing big: a memory-backed scratch folder where there is one.
if [ -z "${VGR_FUZZ_TMP:-}" ] && [ -d /dev/shm ] && [ -w /dev/shm ]; then export VGR_FUZZ_TMP=/dev/shm; fi
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
WORK="${FUZZ_WORK:-$BUILD/corpus}"
mkdir -p "$BUILD/findings" "$BUILD/logs"
failed=()
for t in $TARGETS; do
  case "$t" in
    npy) max_len=4096 dict=npy ;;
    npz) max_len=8192 dict=npz ;;
    model | scene) max_len=16384 dict=json ;;
    checkpoint) max_len=32768 dict=json ;;
    *) echo "fuzz: unknown target '$t'" >&2; exit 2 ;;
  esac
  mkdir -p "$WORK/$t"
  log="$BUILD/logs/$t.log"
  rc=0
  "$BUILD/tests/fuzz/fuzz_$t" -max_total_time="$SECS" -timeout=10 -rss_limit_mb=2048 -max_len="$max_len" \
    -dict="tests/fuzz/dict/$dict.dict" -use_value_profile=1 -print_final_stats=1 \
    -artifact_prefix="$BUILD/findings/$t-" "$WORK/$t" "tests/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || true)
  cov=$(grep -E '^#[0-9]+.*(DONE|pulse|NEW|REDUCE)' "$log" | tail -1 | grep -o 'cov: [0-9]* ft: [0-9]*' || true)
  if [ "$rc" -eq 0 ]; then
    echo "fuzz: $t: ${runs:-?} runs in ${SECS} s, ${cov:-no coverage line}, corpus $(ls "$WORK/$t" | wc -l) files: clean"
  else
    echo "fuzz: $t: FAILED (exit $rc) after ${runs:-?} runs; log $log:"
    grep -E 'ERROR|runtime error|invariant|threw|SUMMARY|Test unit written' "$log" | head -20 || tail -30 "$log"
    unit=$(grep -o 'Test unit written to .*' "$log" | tail -1 | sed 's/^Test unit written to //' || true)
    if [ -n "$unit" ] && [ -f "$unit" ]; then
      echo "fuzz: reproduce with: $BUILD/tests/fuzz/fuzz_$t $unit"
      if [ "$(stat -c %s "$unit")" -lt 8192 ]; then echo "fuzz: the input in base64:"; base64 -w 100 "$unit"; fi
    fi
    failed+=("$t")
  fi
done
echo "fuzz: total $(( $(date +%s) - start )) s"
if [ "${#failed[@]}" -gt 0 ]; then
  echo "fuzz: findings in: ${failed[*]} (inputs in $BUILD/findings)" >&2
  exit 1
fi
