#!/usr/bin/env bash
# One-command setup: installs every Debian package codetalker needs and builds it.
# Idempotent; run as root (or with sudo) on Debian 12.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config
  libtorch-dev libopenblas-dev          # tensors/autograd; OpenBLAS, not the 30x slower reference BLAS
  libsndfile1-dev libsoxr-dev           # audio decode + resampling
  libcairo2-dev                         # PNG/SVG plots (eval, lipdist, codebook usage)
  libarchive-dev libavformat-dev libavcodec-dev libswresample-dev libavutil-dev  # BIWI prepare: .tgz frames, FLV audio
  libyaml-cpp-dev nlohmann-json3-dev libcli11-dev zlib1g-dev
  libgtest-dev libgmock-dev
  libegl-dev libgles-dev libegl-mesa0 libgl1-mesa-dri libpng-dev  # headless OpenGL (EGL surfaceless, llvmpipe) + PNG
  libavformat-dev libavcodec-dev libswscale-dev libavutil-dev      # in-process H.264 (libx264) + AAC video encoding
  clang libclang-rt-14-dev              # libFuzzer + sanitizers for tests/fuzz
  python3-torch python3-numpy           # optional cross-checks of file formats in tests
  libespeak-ng-dev                      # synth-data: eSpeak NG speech + phoneme events
  python3-scipy                         # optional: prepare tests compare wav bytes with scipy.io.wavfile
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# One thread pool: LibTorch's intra-op pool does the parallel work, so OpenBLAS
# must not spin up its own threads on top (see docs/PERFORMANCE.md).
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null
cmake --build "$BUILD_DIR" -j"$(nproc)"
