// libFuzzer target: glTF/GLB scenes (tinygltf + meshopt + Draco + quantization) must either
// read with in-range triangles and consistent morph targets or raise codetalker::Error.
#include <cstddef>
#include <cstdint>

#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "scene_invariants.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const codetalker::io::Scene s = codetalker::io::read_gltf_bytes(data, size, "fuzz.glb");
    check_scene_invariants(s);
  } catch (const codetalker::Error&) {
  }
  return 0;
}
