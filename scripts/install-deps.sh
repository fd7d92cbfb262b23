#!/usr/bin/env bash
# Installs vgr's build and test dependencies from Debian 12's archive (needs root or sudo).
# Used by the README's commands, .ci/run and the Dockerfile, so every build starts the same way.
# --fuzz: also clang and its libFuzzer / sanitizer runtimes, for scripts/fuzz.sh (docs/reliability.md).
set -euo pipefail

PKGS=(
  build-essential cmake ninja-build ccache pkg-config
  opencl-headers opencl-clhpp-headers ocl-icd-opencl-dev ocl-icd-libopencl1 clinfo
  pocl-opencl-icd mesa-opencl-icd
  libclblast-dev
  libopencv-dev opencv-doc
  libeigen3-dev
  zlib1g-dev
  libopenimageio-dev
  doctest-dev libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev
)
if [ "${1:-}" = "--fuzz" ]; then PKGS+=(clang libclang-rt-14-dev); fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -eq 0 ]; then
  echo "install-deps: all ${#PKGS[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install-deps: done"
