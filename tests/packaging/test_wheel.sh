#!/bin/sh
# ctest packaging_wheel: the Python package as users install it, away from the checkout.
#   `pip wheel --no-build-isolation` (the in-tree backend reusing BUILD_DIR: nothing compiled
#   twice) → the wheel's files; `pip install --no-build-isolation SOURCE_DIR` into a fresh venv
#   (--system-site-packages for Debian's numpy; pip itself is Debian's) outside the checkout →
#   from another folder: the bundled model, a golden parity check and a stream
#   (tests/python/test_module.py against the installed package), `mypy --strict` on
#   typed_example.py, which also runs → `pip uninstall` leaves nothing.
#   test_wheel.sh BUILD_DIR SOURCE_DIR PYTHON SHARED_DIR
set -eu
build=$1 src=$2 python=$3 shared=$4
fail() { echo "FAILED: $*" >&2; exit 1; }
run() {  # run LOG CMD...: the command's output goes to LOG, shown on failure
  log=$1; shift
  "$@" >"$log" 2>&1 || { cat "$log" >&2; fail "$*"; }
}
# Debian's pip and venv (scripts/setup.sh installs them); without them: skipped (77).
"$python" -c 'import pip, venv' 2>/dev/null || { echo "skipped: no pip/venv for $python (python3-pip, python3-venv)"; exit 77; }
work=$(mktemp -d "${TMPDIR:-/tmp}/codetalker-wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT
export CODETALKER_BUILD_DIR="$build" PIP_NO_INDEX=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
version=$(sed -n 's/^project(codetalker VERSION \([0-9.]*\).*/\1/p' "$src/CMakeLists.txt")

# The wheel: module, stubs, package data.
(cd "$src" && run "$work/wheel.log" "$python" -m pip wheel --no-build-isolation --no-deps -w "$work/dist" .)
wheel=$(ls "$work"/dist/codetalker-"$version"-cp3*-linux_x86_64.whl) || fail "no wheel in $work/dist"
"$python" -m zipfile -l "$wheel" | awk 'NR > 1 {print $1}' >"$work/wheel.txt"
for f in codetalker/__init__.py codetalker/__init__.pyi codetalker/_types.py codetalker/py.typed codetalker/data/models/synth_stage1.pth.tar \
         codetalker/data/models/synth_stage2.pth.tar codetalker/data/models/synth_face.ply \
         codetalker/data/config/synth/stage2.yaml codetalker/data/config/synth/wav2vec2/config.json \
         codetalker/data/config/vocaset/stage2.yaml "codetalker-$version.dist-info/RECORD"; do
  grep -qx "$f" "$work/wheel.txt" || fail "$(basename "$wheel") lacks $f"
done
grep -q '^codetalker/_codetalker\.cpython-.*\.so$' "$work/wheel.txt" || fail "no compiled module in the wheel"
echo "$(basename "$wheel"): $(wc -l <"$work/wheel.txt") files, $(wc -c <"$wheel") bytes"

# Installed from the checkout into a fresh venv (Debian's pip through the system site).
run "$work/venv.log" "$python" -m venv --system-site-packages --without-pip "$work/venv"
py=$work/venv/bin/python
run "$work/install.log" "$py" -m pip install --no-build-isolation "$src"
site=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["platlib"])')
so=$(ls "$site"/codetalker/_codetalker*.so) || fail "not installed in $site"
if readelf -d "$so" | grep -E 'RPATH|RUNPATH' | grep -q "$build\|$src"; then fail "$so looks into the build tree"; fi
if ldd "$so" | grep -q 'not found'; then ldd "$so" >&2; fail "$so: libraries not found"; fi

mkdir "$work/elsewhere"
cd "$work/elsewhere"
run "$work/bundled.log" "$py" -c "
import sys, numpy as np, codetalker
assert codetalker.__file__.startswith(sys.argv[1]), codetalker.__file__
files = codetalker.bundled_files()
assert str(files.checkpoint).startswith(sys.argv[1]), files
m = codetalker.Animator.bundled()
v, faces = codetalker.load_face(files.face)
t = np.arange(16000) / 16000.0
speech = (0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t))).astype(np.float32)
a = m.animate(speech, v, 'SynthFace_01')
s = m.stream(v, 'SynthFace_01')
b = np.concatenate([s.push(speech[:7000]), s.push(speech[7000:]), s.finish()])
assert a.shape == b.shape and a.shape[1] == 4036 * 3 and a.shape[0] >= 29, (a.shape, b.shape)  # 1 s at 30 fps
print('bundled model from', files.checkpoint.parent, 'animates and streams', a.shape)
" "$site"
cat "$work/bundled.log"
# Golden parity and a stream through the installed package (the test file is read from the
# checkout, the module from the venv: `import codetalker` finds no other).
CODETALKER_SHARED_DEFAULT=$shared CODETALKER_SOURCE_DIR=/nonexistent run "$work/golden.log" "$py" \
  "$src/tests/python/test_module.py" -v Golden.test_animate_matches_the_originals_prediction \
  Streaming.test_pieces_of_any_size_give_the_offline_frame_count_and_the_same_frames
grep -q "skipped" "$work/golden.log" && { cat "$work/golden.log" >&2; echo "golden parity skipped (no shared/)"; }
echo "golden parity and stream (installed package): $(tail -n 1 "$work/golden.log")"

# The stubs: mypy --strict accepts a small program, which then runs.
if "$py" -c 'import mypy' 2>/dev/null; then
  cp "$(dirname "$0")/typed_example.py" .
  run "$work/mypy.log" "$py" -m mypy --strict --no-incremental --cache-dir "$work/mypy-cache" typed_example.py
  echo "mypy --strict: $(tail -n 1 "$work/mypy.log")"
  # ... and refuses a wrong call (the stubs type the API, not Any).
  printf 'import codetalker\nm = codetalker.Animator.bundled()\nn: int = m.animate([0.0], [0.0], 3)\n' >wrong.py
  if "$py" -m mypy --strict --no-incremental --cache-dir "$work/mypy-cache" wrong.py >"$work/mypy-wrong.log" 2>&1; then
    fail "mypy accepted wrong.py"
  fi
  grep -q 'incompatible type "int"; expected "str"' "$work/mypy-wrong.log" || { cat "$work/mypy-wrong.log" >&2; fail "mypy's complaint"; }
else
  echo "mypy absent (Debian python3-mypy): stubs not type-checked"
fi
"$py" -c "
import numpy as np, wave, codetalker
t = np.arange(12000) / 16000.0
x = (0.3 * np.sin(2 * np.pi * 180 * t) * 32767).astype('<i2')
with wave.open('speech.wav', 'wb') as w:
    w.setnchannels(1); w.setsampwidth(2); w.setframerate(16000); w.writeframes(x.tobytes())"
run "$work/example.log" "$py" typed_example.py speech.wav anim.glb
[ -s anim.glb ] && [ -s anim.wav ] || fail "typed_example.py wrote no anim.glb/anim.wav"

# Uninstalled: nothing of it stays in the venv.
run "$work/uninstall.log" "$py" -m pip uninstall -y codetalker
left=$(find "$work/venv" -name '*codetalker*')
[ -z "$left" ] || fail "left after pip uninstall: $left"
"$py" -c 'import codetalker' 2>/dev/null && fail "codetalker still importable after uninstall"
echo "PASSED"
