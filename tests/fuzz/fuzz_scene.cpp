// libFuzzer target: glTF/GLB scenes (tinygltf + meshopt + Draco + quantization) must either
// read with in-range triangles and consistent morph targets or raise codetalker::Error.
#include <cstddef>
#include <cstdint>
#include <cstdlib>

#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const codetalker::io::Scene s = codetalker::io::read_gltf_bytes(data, size, "fuzz.glb");
    for (const auto& m : s.meshes) {
      if (m.positions.size() % 3 || m.triangles.size() % 3) std::abort();
      for (int32_t t : m.triangles)
        if (t < 0 || t >= m.num_vertices()) std::abort();
      for (const auto& t : m.targets)
        if (t.deltas.size() != m.positions.size()) std::abort();
    }
  } catch (const codetalker::Error&) {
  }
  return 0;
}
