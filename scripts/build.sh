#!/usr/bin/env bash
# Configures and builds vgr into build/ (Ninja, RelWithDebInfo unless BUILD_TYPE is set; JOBS parallel
# compiles, default all cores). Shared by scripts/test.sh, scripts/demo.sh and the Dockerfile.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-RelWithDebInfo}" ${CMAKE_ARGS:-} >/dev/null
cmake --build build -j "${JOBS:-$(nproc)}"
