#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, ASan + UBSan) and runs each for a bounded
# time: scripts/fuzz.sh [SECONDS_PER_TARGET=60] [TARGET ...]
# Corpora grow in build-fuzz/corpus/<target>; crashes land in build-fuzz/artifacts/.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET=${1:-60}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(fuzz_npy fuzz_ply fuzz_pickle fuzz_checkpoint fuzz_safetensors fuzz_yaml fuzz_audio fuzz_overrides
                                   fuzz_prepare_vocaset fuzz_scene fuzz_assimp)

CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCODETALKER_WITH_TORCH=OFF -DCODETALKER_FUZZ=ON >/dev/null
cmake --build build-fuzz -j"$(nproc)" --target "${TARGETS[@]}"

mkdir -p build-fuzz/artifacts
status=0
for t in "${TARGETS[@]}"; do
  seeds=tests/fuzz/seeds/${t#fuzz_}
  regressions=tests/fuzz/regressions/${t#fuzz_}
  [ -d "$regressions" ] || regressions=
  corpus=build-fuzz/corpus/$t
  mkdir -p "$corpus"
  echo "== $t: ${SECONDS_PER_TARGET}s"
  rc=0
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 ASAN_OPTIONS=detect_leaks=1 \
    "build-fuzz/tests/$t" -max_total_time="$SECONDS_PER_TARGET" -max_len=65536 -rss_limit_mb=2048 -timeout=10 \
    -artifact_prefix=build-fuzz/artifacts/"$t"- -print_final_stats=1 "$corpus" "$seeds" ${regressions:+"$regressions"} >"build-fuzz/$t.log" 2>&1 || rc=$?
  grep -E "^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::peak_rss_mb)" "build-fuzz/$t.log" || true
  if [ $rc -ne 0 ]; then
    echo "!! $t exited $rc: see build-fuzz/$t.log and build-fuzz/artifacts/"
    # The report itself, so that a CI log names the fault and the input that found it.
    grep -E "ERROR:|SUMMARY:|^ +#[0-9]+ 0x|Test unit written to" "build-fuzz/$t.log" | head -24 || true
    status=1
  fi
done
exit $status
