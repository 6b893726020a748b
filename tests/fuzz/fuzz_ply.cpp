// libFuzzer target: PLY (and, for inputs not starting with "ply", OBJ) parsing
// must either succeed with in-range faces or raise codetalker::Error.
#include <cstddef>
#include <cstdint>
#include <cstdlib>

#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const bool ply = size >= 3 && data[0] == 'p' && data[1] == 'l' && data[2] == 'y';
    codetalker::io::Mesh m = ply ? codetalker::io::read_ply_bytes(data, size, "fuzz.ply")
                                 : codetalker::io::read_obj_bytes(data, size, "fuzz.obj");
    if (m.vertices.size() % 3 || m.faces.size() % 3) std::abort();
    for (int32_t f : m.faces)
      if (f < 0 || f >= m.num_vertices()) std::abort();
  } catch (const codetalker::Error&) {
  }
  return 0;
}
