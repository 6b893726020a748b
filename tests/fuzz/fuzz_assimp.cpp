// libFuzzer target: the formats read through Assimp (FBX, DAE, 3DS, STL; the first byte picks
// which importer the rest is given to) must either read with in-range triangles and
// consistent morph targets or raise codetalker::Error. Assimp itself is not instrumented:
// this finds what our reading of its scenes does wrong, and Assimp's crashes.
#include <cstddef>
#include <cstdint>

#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "scene_invariants.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  static const char* const kFormats[] = {"fbx", "dae", "3ds", "stl"};
  try {
    const codetalker::io::Scene s = codetalker::io::read_assimp_bytes(data + 1, size - 1, kFormats[data[0] % 4], "fuzz", 5.0);
    check_scene_invariants(s);
  } catch (const codetalker::Error&) {
  }
  return 0;
}
