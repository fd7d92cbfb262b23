#!/usr/bin/env bash
# Owns: the sanitizer run of the whole test suite (docs/reliability.md): vgr_cli and vgr_tests built with
# AddressSanitizer + UndefinedBehaviorSanitizer (-DVGR_SANITIZE=ON) into build-asan/, then every ctest case
# run under them. Any report fails its case: ASan stops at the first error; UBSan halts too
# (halt_on_error=1) with a stack trace; LeakSanitizer runs at every process exit, with the allocations the
# OpenCL drivers keep until exit suppressed (tests/lsan.supp: Mesa's rusticl leaks its SPIR-V kernel info;
# a leak is suppressed only when its allocation stack passes through a driver library).
# Usage: scripts/sanitize.sh [ctest arguments, e.g. -R splat]. JOBS (default nproc) sets the build and
# ctest parallelism; SANITIZE_BUILD_DIR the build folder.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
BUILD="${SANITIZE_BUILD_DIR:-build-asan}"
JOBS="${JOBS:-$(nproc)}"
# -O1 keeps the build and the host code quick; asserts stay on (no NDEBUG).
cmake -S . -B "$BUILD" -G Ninja -DVGR_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" >/dev/null
start=$(date +%s)
cmake --build "$BUILD" -j "$JOBS" --target vgr_cli vgr_tests
built=$(date +%s)
export ASAN_OPTIONS="detect_leaks=1:fast_unwind_on_malloc=0:abort_on_error=0:halt_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export LSAN_OPTIONS="suppressions=$PWD/tests/lsan.supp:print_suppressions=0${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
rc=0
ctest --test-dir "$BUILD" --output-on-failure -j "$JOBS" "$@" || rc=$?
echo "sanitize: build $((built - start)) s, tests $(( $(date +%s) - built )) s, ctest exit $rc"
exit $rc
