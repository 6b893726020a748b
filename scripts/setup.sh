#!/usr/bin/env bash
# One-command setup: installs every Debian package codetalker needs and builds it.
# Idempotent; run as root (or with sudo) on Debian 12.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config
  libtorch-dev libopenblas-dev          # tensors/autograd; OpenBLAS, not the 30x slower reference BLAS
  libgloo-dev                           # Gloo's headers, which LibTorch's c10d ProcessGroupGloo.hpp includes
                                        # (data-parallel training: src/train/distributed.cpp)
  libsndfile1-dev libsoxr-dev           # audio decode + resampling
  libcairo2-dev                         # PNG/SVG plots (eval, lipdist, codebook usage); video labels' text
  fonts-dejavu-core                     # the sans-serif face cairo finds through fontconfig for those labels
  libarchive-dev libavformat-dev libavcodec-dev libswresample-dev libavutil-dev  # BIWI prepare: .tgz frames, FLV audio
  libyaml-cpp-dev nlohmann-json3-dev libcli11-dev zlib1g-dev
  libdeflate-dev                        # checkpoint CRC-32 with carry-less multiplication (3x zlib's)
  libxxhash-dev                         # content keys of the on-disk folded-feedback cache (XXH3-128)
  libgtest-dev libgmock-dev
  libegl-dev libgles-dev libegl-mesa0 libgl1-mesa-dri libpng-dev  # headless OpenGL (EGL surfaceless, llvmpipe) + PNG
  libavformat-dev libavcodec-dev libswscale-dev libavutil-dev      # in-process H.264 (libx264) + AAC video encoding
  clang libclang-rt-14-dev              # libFuzzer + sanitizers for tests/fuzz
  python3-torch python3-numpy           # optional cross-checks of file formats in tests
  libespeak-ng-dev                      # synth-data: eSpeak NG speech + phoneme events
  python3-scipy                         # optional: prepare tests compare wav bytes with scipy.io.wavfile
  libboost-dev libsqlite3-dev           # both servers: Boost.Beast (HTTP) + SQLite (WAL) study database
  libcpp-httplib-dev                    # HTTP client of the server tests and of `bench --serve`
  nginx-light curl                      # serve_nginx test: docs/examples/nginx-codetalker.conf in front of `serve`
  chromium nodejs                       # study_browser test: headless Chromium driven by Node (playwright-core);
                                        # gltf_validator test: the Khronos glTF validator under Node
  pybind11-dev python3-dev              # the Python package (build/python/codetalker/) for Debian's python3
  python3-pip python3-venv python3-mypy # pip install/wheel of it (pyproject.toml), a venv, its stubs checked (tests/packaging)
  libtinygltf-dev libmeshoptimizer-dev libdraco-dev libassimp-dev  # characters: glTF (meshopt, Draco), FBX/DAE/...
  libeigen3-dev                         # retargeting: sparse solves of the non-rigid registration
  libsuitesparse-dev                    # ... factorised by CHOLMOD (supernodal; Eigen's own without it)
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

# The browser test's one npm module (playwright-core, pinned by package-lock.json;
# it drives Debian's /usr/bin/chromium and downloads no browser).
if [ ! -d tests/browser/node_modules/playwright-core ]; then
  if command -v npm >/dev/null; then
    (cd tests/browser && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error)
  else
    echo "setup.sh: npm not found: the study_browser test will fail (CODETALKER_SKIP_BROWSER_TEST=1 skips it)" >&2
  fi
fi

# three.js for the web viewer of `codetalker serve` (pinned by web/viewer/package-lock.json;
# CMake embeds it into the binary, so it must be here before configuring).
if [ ! -f web/viewer/node_modules/three/build/three.module.js ]; then
  if command -v npm >/dev/null; then
    (cd web/viewer && npm ci --no-audit --no-fund --loglevel=error)
  else
    echo "setup.sh: npm not found: codetalker serve is built without its web viewer" >&2
  fi
fi

# The glTF test's one npm module (gltf-validator: the Khronos validator, pinned by
# tests/gltf/package-lock.json).
if [ ! -d tests/gltf/node_modules/gltf-validator ]; then
  if command -v npm >/dev/null; then
    (cd tests/gltf && npm ci --no-audit --no-fund --loglevel=error)
  else
    echo "setup.sh: npm not found: the gltf_validator test will fail (CODETALKER_SKIP_GLTF_VALIDATOR=1 skips it)" >&2
  fi
fi

# One thread pool: LibTorch's intra-op pool does the parallel work, so OpenBLAS
# must not spin up its own threads on top (README.md, "Threads").
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null
cmake --build "$BUILD_DIR" -j"$(nproc)"
