// The character's scene joined for rendering: its animated mesh and the file's other meshes
// moved with it by retarget::SceneMotion (include/codetalker/character.h).
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget/scene_motion.h"

namespace codetalker::character {

SceneAnimation scene_animation(const Character& c, const float* frames, int64_t num_frames) {
  SceneAnimation out;
  const retarget::Fit& fit = c.retarget().fit();
  const int64_t vt = c.target_vertices();
  out.num_frames = num_frames;
  out.triangles = c.target_triangles();
  out.meshes.push_back(c.target_mesh());
  out.num_vertices = vt;
  // The other meshes: those of the scene file the target came from, but the target itself.
  io::Scene scene;
  const std::string file = c.has_rig() ? c.target_path() : fit.target_name;
  std::error_code ec;
  if (!file.empty() && std::filesystem::exists(file, ec)) scene = io::read_scene(file);
  std::vector<std::vector<float>> moved;  // per scene mesh: num_frames x V_m*3
  size_t self = 0;
  if (scene.meshes.size() > 1) {
    self = io::pick_scene_mesh(scene, c.target_mesh());
    const retarget::SceneMotion motion(scene, self, fit.target_rest, retarget::scene_motion_options(fit));
    moved = motion.animate(frames, num_frames);
    for (size_t m = 0; m < scene.meshes.size(); ++m) {
      if (m == self) continue;
      for (int32_t i : scene.meshes[m].triangles) out.triangles.push_back(static_cast<int32_t>(out.num_vertices + i));
      out.num_vertices += scene.meshes[m].num_vertices();
      out.meshes.push_back(scene.meshes[m].name);
    }
  }
  out.frames.reserve(static_cast<size_t>(num_frames * out.num_vertices * 3));
  for (int64_t t = 0; t < num_frames; ++t) {
    out.frames.insert(out.frames.end(), frames + t * 3 * vt, frames + (t + 1) * 3 * vt);
    for (size_t m = 0; m < moved.size(); ++m) {
      if (m == self) continue;
      const size_t w = static_cast<size_t>(3 * scene.meshes[m].num_vertices());
      out.frames.insert(out.frames.end(), moved[m].begin() + static_cast<std::ptrdiff_t>(t * w),
                        moved[m].begin() + static_cast<std::ptrdiff_t>((t + 1) * w));
    }
  }
  return out;
}

}  // namespace codetalker::character
