#!/usr/bin/env bash
# Builds (via setup.sh, idempotent) and runs every test. Tests that need
# ../shared or Debian's python3-torch skip with a message when those are absent.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
BUILD_DIR=${BUILD_DIR:-build}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j"$(nproc)" "$@"
