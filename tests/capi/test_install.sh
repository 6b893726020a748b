#!/bin/sh
# ctest capi_install: `cmake --install` into build/test-tmp, then against the INSTALLED tree:
# the C example built with find_package(codetalker) and with pkg-config, run on the bundled
# model (byte-equal to the installed CLI's predict), and the installed CLI's demo run from a
# copy of the installed tree outside the checkout (so it cannot fall back to the sources), and
# the installed Python package (lib/python3/dist-packages/codetalker) giving predict's frames with
# the model it finds in share/codetalker (Animator.bundled()).
#   test_install.sh BUILD_DIR SOURCE_DIR CMAKE C_COMPILER
set -eu
build=$1 src=$2 cmake=$3 cc=$4
work=$build/test-tmp/capi-install-$$
rm -rf "$work"
mkdir -p "$work"
prefix=$work/prefix
fail() { echo "FAILED: $*" >&2; exit 1; }
run() {  # run LOG CMD...: the command's output goes to LOG, shown on failure
  log=$1; shift
  "$@" >"$log" 2>&1 || { cat "$log" >&2; fail "$*"; }
}

run "$work/install.log" "$cmake" --install "$build" --prefix "$prefix"
pc=$(find "$prefix" -name codetalker.pc)
[ -n "$pc" ] || fail "no codetalker.pc installed"
libdir=$(dirname "$(dirname "$pc")")
for f in "$libdir/libcodetalker.so" "$libdir/cmake/codetalker/codetalkerConfig.cmake" \
         "$prefix/include/codetalker/codetalker_c.h" "$prefix/include/codetalker/codetalker.h" \
         "$prefix/include/codetalker/engine_mode.h" "$prefix/include/codetalker/io/error.h" "$prefix/bin/codetalker" \
         "$prefix/share/codetalker/models/synth_stage1.pth.tar" "$prefix/share/codetalker/models/synth_stage2.pth.tar" \
         "$prefix/share/codetalker/models/synth_face.ply" "$prefix/share/codetalker/config/synth/stage2.yaml" \
         "$prefix/share/codetalker/config/synth/wav2vec2/config.json"; do
  [ -e "$f" ] || fail "not installed: $f"
done
echo "installed into $prefix"

# The .so exports the C API and the public C++ API, nothing of the internals.
nm -DC --defined-only "$libdir/libcodetalker.so" >"$work/exports.txt"
grep -q ' ct_animate$' "$work/exports.txt" || fail "ct_animate not exported"
grep -q 'codetalker::Animator::animate(' "$work/exports.txt" || fail "codetalker::Animator::animate not exported"
if grep -q 'codetalker::io::\|YAML::' "$work/exports.txt"; then fail "internal symbols exported: $(grep -m3 'codetalker::io::\|YAML::' "$work/exports.txt")"; fi
echo "exports: $(grep -c ' ct_' "$work/exports.txt") ct_* functions, $(grep -c 'codetalker::' "$work/exports.txt") codetalker:: symbols"

# The example against the installed package: find_package(codetalker), then pkg-config.
run "$work/example-configure.log" "$cmake" -S "$src/examples/c" -B "$work/example" -DCMAKE_PREFIX_PATH="$prefix" \
  -DCMAKE_C_COMPILER="$cc" -DCMAKE_BUILD_TYPE=Release -DCMAKE_C_FLAGS="-Wall -Wextra -Wpedantic -Werror"
run "$work/example-build.log" "$cmake" --build "$work/example"
flags=$(PKG_CONFIG_PATH="$libdir/pkgconfig" pkg-config --cflags --libs codetalker) || fail "pkg-config codetalker"
echo "pkg-config --cflags --libs codetalker: $flags"
# shellcheck disable=SC2086  # the flags are words
run "$work/example-pc.log" "$cc" -std=c99 -Wall -Wextra -Wpedantic -Werror "$src/examples/c/animate.c" $flags \
  -Wl,-rpath,"$libdir" -o "$work/ct_animate_pc"

# The installed CLI, copied outside the checkout: the demo finds the bundled model in share/.
outside=$(mktemp -d "${TMPDIR:-/tmp}/codetalker-installed.XXXXXX")
trap 'rm -rf "$outside"' EXIT
cp -a "$prefix/bin" "$prefix/share" "$outside/"
mkdir "$outside/run"
(cd "$outside/run" && "$outside/bin/codetalker" -q demo --no-video --out demo) >"$work/demo.log" 2>&1 ||
  { cat "$work/demo.log" >&2; fail "installed codetalker demo"; }
grep -q '^animated' "$work/demo.log" || { cat "$work/demo.log" >&2; fail "demo did not animate"; }
[ -s "$outside/run/demo/out.npy" ] && [ -s "$outside/run/demo/speech.wav" ] || fail "demo wrote no out.npy/speech.wav"
head -n 1 "$work/demo.log"

# Both example builds on the demo's speech = the installed CLI's predict, byte for byte.
share=$prefix/share/codetalker
wav=$outside/run/demo/speech.wav
for exe in "$work/example/ct_animate_c" "$work/ct_animate_pc"; do
  run "$work/example-run.log" "$exe" "$share/config/synth/stage2.yaml" "$share/models/synth_stage2.pth.tar" \
    "$share/models/synth_stage1.pth.tar" "$share/config/synth/wav2vec2" "$wav" "$share/models/synth_face.ply" \
    "$work/$(basename "$exe").npy" SynthFace_01
done
run "$work/predict.log" "$prefix/bin/codetalker" -q predict --config "$share/config/synth/stage2.yaml" \
  --checkpoint "$share/models/synth_stage2.pth.tar" --vqvae "$share/models/synth_stage1.pth.tar" \
  --wav2vec2 "$share/config/synth/wav2vec2" --wav "$wav" --template "$share/models/synth_face.ply" \
  --condition SynthFace_01 --out "$work/predict.npy"
cmp "$work/ct_animate_c.npy" "$work/predict.npy" || fail "find_package example != codetalker predict"
cmp "$work/ct_animate_pc.npy" "$work/predict.npy" || fail "pkg-config example != codetalker predict"
echo "examples = codetalker predict: $(wc -c <"$work/predict.npy") bytes"

# The installed Python package (prefix/lib/python3/dist-packages/codetalker) animates the same
# frames, with the bundled model it finds in prefix/share/codetalker.
py=$prefix/lib/python3/dist-packages
ls "$py"/codetalker/_codetalker*.so "$py"/codetalker/__init__.py "$py"/codetalker/__init__.pyi "$py"/codetalker/_types.py "$py"/codetalker/py.typed \
  >/dev/null 2>&1 || fail "Python package not installed under $py"
(cd "$outside/run" && PYTHONPATH="$py" /usr/bin/python3 -c "
import os, sys, numpy as np, codetalker
s = sys.argv[1]
assert os.path.samefile(codetalker.bundled_files().checkpoint, s + '/models/synth_stage2.pth.tar'), codetalker.bundled_files()
m = codetalker.Animator.bundled()
v, _ = codetalker.load_face(s + '/models/synth_face.ply')
a = m.animate(codetalker.load_audio(sys.argv[2]), v, 'SynthFace_01')
assert codetalker.__file__.startswith(sys.argv[4]), codetalker.__file__
assert np.array_equal(a, np.load(sys.argv[3])), 'python != predict'
print('python package (installed) = codetalker predict:', a.shape)
" "$share" "$wav" "$work/predict.npy" "$py") >"$work/python.log" 2>&1 || { cat "$work/python.log" >&2; fail "installed Python package"; }
cat "$work/python.log"
echo "PASSED"
