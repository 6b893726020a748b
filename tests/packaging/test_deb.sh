#!/bin/sh
# ctest packaging_deb: `cpack -G DEB` on the build folder, then the package inspected without
# installing it: dpkg-deb -I (name, version, architecture, Depends from dpkg-shlibdeps and the
# drivers, the ldconfig trigger and no maintainer scripts), dpkg-deb -c (the CLI, the versioned shared library, headers, CMake and pkg-config
# files, the bundled model and configs under /usr/share/codetalker; nothing outside /usr, no
# Python module), the library's SONAME and exports (nm -D: the C API and codetalker.h's C++ API
# only), and the unpacked CLI's selfcheck finding its share/codetalker.
#   test_deb.sh BUILD_DIR CPACK SOURCE_DIR
set -eu
build=$1 cpack=$2 src=$3
fail() { echo "FAILED: $*" >&2; exit 1; }
work=$build/test-tmp/packaging-deb
rm -rf "$work"
mkdir -p "$work"
version=$(sed -n 's/^project(codetalker VERSION \([0-9.]*\).*/\1/p' "$src/CMakeLists.txt")

"$cpack" -G DEB --config "$build/CPackConfig.cmake" -B "$work" >"$work/cpack.log" 2>&1 || { cat "$work/cpack.log" >&2; fail cpack; }
deb=$work/codetalker_${version}_amd64.deb
[ -f "$deb" ] || { cat "$work/cpack.log" >&2; fail "no $deb"; }
echo "$(basename "$deb"): $(wc -c <"$deb") bytes"

dpkg-deb -I "$deb" >"$work/info.txt"
field() { sed -n "s/^ $1: //p" "$work/info.txt"; }
[ "$(field Package)" = codetalker ] && [ "$(field Version)" = "$version" ] && [ "$(field Architecture)" = amd64 ] ||
  { cat "$work/info.txt" >&2; fail "package fields"; }
# ldconfig through a trigger, no maintainer scripts: `apt remove` leaves no "rc" state behind.
grep -q '^ *[0-9]* bytes, *[0-9]* lines *triggers' "$work/info.txt" || { cat "$work/info.txt" >&2; fail "no triggers file"; }
if grep -q 'postinst\|postrm\|preinst\|prerm' "$work/info.txt"; then cat "$work/info.txt" >&2; fail "maintainer scripts in the package"; fi
depends=$(field Depends)
echo "Depends: $depends"
for d in libc6 libstdc++6 libtorch libsndfile1 libsoxr0 libavformat libespeak-ng1 libegl1 libegl-mesa0 libgl1-mesa-dri \
         fonts-dejavu-core; do
  echo "$depends" | grep -q "\(^\|, \)$d" || fail "Depends lacks $d"
done

dpkg-deb -c "$deb" | awk '{print $6}' >"$work/files.txt"
for f in ./usr/bin/codetalker "./usr/lib/libcodetalker.so.$version" ./usr/lib/libcodetalker.so.0 ./usr/lib/libcodetalker.so \
         ./usr/include/codetalker/codetalker.h ./usr/include/codetalker/codetalker_c.h \
         ./usr/lib/cmake/codetalker/codetalkerConfig.cmake ./usr/lib/cmake/codetalker/codetalkerTargets.cmake \
         ./usr/lib/pkgconfig/codetalker.pc ./usr/share/codetalker/models/synth_stage1.pth.tar \
         ./usr/share/codetalker/models/synth_stage2.pth.tar ./usr/share/codetalker/models/synth_face.ply \
         ./usr/share/codetalker/config/synth/stage2.yaml ./usr/share/codetalker/config/vocaset/stage2.yaml; do
  grep -qx "$f" "$work/files.txt" || fail "not in the package: $f"
done
if grep -v '^\./usr/\|^\./$' "$work/files.txt"; then fail "files outside /usr"; fi
if grep -q 'dist-packages\|site-packages' "$work/files.txt"; then fail "the Python module is in the .deb"; fi
echo "files: $(grep -vc '/$' "$work/files.txt") entries under /usr"

dpkg-deb -x "$deb" "$work/root"
lib=$work/root/usr/lib/libcodetalker.so.$version
soname=$(readelf -d "$lib" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
[ "$soname" = libcodetalker.so.0 ] || fail "SONAME '$soname'"
nm -DC --defined-only "$lib" | awk '{$1 = ""; $2 = ""; print substr($0, 3)}' >"$work/exports.txt"
grep -q '^ct_animate$' "$work/exports.txt" || fail "ct_animate not exported"
grep -q '^codetalker::Animator::animate(' "$work/exports.txt" || fail "codetalker::Animator::animate not exported"
others=$(grep -v '^ct_\|^codetalker::\(Animator\|Stream\|load_face\|load_audio\|version\)\|^\(typeinfo\|typeinfo name\|vtable\) for codetalker::\(Error\|FormatError\|Cancelled\)$' "$work/exports.txt" || true)
[ -z "$others" ] || fail "exports beyond the public API: $(echo "$others" | head -n 5)"
echo "SONAME $soname; exports: $(grep -c '^ct_' "$work/exports.txt") ct_* functions, $(grep -c '^codetalker::' "$work/exports.txt") codetalker:: symbols, nothing else"

(cd "$work" && "$work/root/usr/bin/codetalker" selfcheck) >"$work/selfcheck.log" 2>&1 ||
  { cat "$work/selfcheck.log" >&2; fail "the unpacked CLI's selfcheck"; }
echo "unpacked /usr/bin/codetalker selfcheck: $(head -n 1 "$work/selfcheck.log")"
rm -rf "$work/_CPack_Packages" "$work/root"  # the .deb stays for a look
echo "PASSED"
