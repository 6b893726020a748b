// The character's scene joined for rendering: its animated mesh and the file's other meshes at
// rest (include/codetalker/character.h).
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"

namespace codetalker::character {

SceneAnimation scene_animation(const Character& c, const float* frames, int64_t num_frames) {
  SceneAnimation out;
  const int64_t vt = c.target_vertices();
  out.num_frames = num_frames;
  out.triangles = c.target_triangles();
  out.meshes.push_back(c.target_mesh());
  // The other meshes: those of the scene file the target came from, but the target itself.
  std::vector<const io::SceneMesh*> others;
  io::Scene scene;
  const std::string file = c.has_rig() ? c.target_path() : c.retarget().fit().target_name;
  std::error_code ec;
  if (!file.empty() && std::filesystem::exists(file, ec)) {
    scene = io::read_scene(file);
    const size_t self = io::pick_scene_mesh(scene, c.target_mesh());
    for (size_t m = 0; m < scene.meshes.size(); ++m)
      if (m != self) others.push_back(&scene.meshes[m]);
  }
  out.num_vertices = vt;
  for (const io::SceneMesh* m : others) {
    for (int32_t i : m->triangles) out.triangles.push_back(static_cast<int32_t>(out.num_vertices + i));
    out.num_vertices += m->num_vertices();
    out.meshes.push_back(m->name);
  }
  out.frames.reserve(static_cast<size_t>(num_frames * out.num_vertices * 3));
  for (int64_t t = 0; t < num_frames; ++t) {
    out.frames.insert(out.frames.end(), frames + t * 3 * vt, frames + (t + 1) * 3 * vt);
    for (const io::SceneMesh* m : others) out.frames.insert(out.frames.end(), m->positions.begin(), m->positions.end());
  }
  return out;
}

}  // namespace codetalker::character
