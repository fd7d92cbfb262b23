#!/usr/bin/env bash
# README command 2: installs the dependencies, builds, and runs the whole test suite (every device test
# on every OpenCL device present: PoCL, and Mesa's rusticl where installed).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
ctest --test-dir build --output-on-failure -j "$(nproc)"
