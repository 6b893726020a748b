#!/usr/bin/env bash
# Builds (via setup.sh, idempotent) and runs every test. Tests that need
# ../shared or Debian's python3-torch skip with a message when those are absent.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
BUILD_DIR=${BUILD_DIR:-build}
# One BLAS thread per test process: ctest runs one process per core, and a BLAS pool per
# process as large as the machine would oversubscribe it (cores x cores threads spinning).
export CODETALKER_THREADS=${CODETALKER_THREADS:-1}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j"$(nproc)" "$@"
