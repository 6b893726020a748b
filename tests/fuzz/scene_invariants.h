// What every scene a reader returns must hold (fuzz_scene, fuzz_assimp): whole triangles and
// vertices, indices in range, one delta per coordinate in every morph target.
#pragma once

#include <cstdint>
#include <cstdlib>

#include "codetalker/io/scene.h"

inline void check_scene_invariants(const codetalker::io::Scene& s) {
  for (const auto& m : s.meshes) {
    if (m.positions.size() % 3 || m.triangles.size() % 3) std::abort();
    for (int32_t t : m.triangles)
      if (t < 0 || t >= m.num_vertices()) std::abort();
    for (const auto& t : m.targets)
      if (t.deltas.size() != m.positions.size()) std::abort();
    if (!m.texcoords.empty() && m.texcoords.size() != size_t(m.num_vertices()) * 2) std::abort();
    if (m.material < -1 || m.material >= int64_t(s.materials.size())) std::abort();
  }
  for (const auto& mat : s.materials)
    if (mat.image < -1 || mat.image >= int64_t(s.images.size())) std::abort();
}
