// Character scenes as .glb (include/codetalker/export/character.h).
#include "codetalker/export/character.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <unordered_map>

#include "codetalker/io/error.h"
#include "codetalker/retarget/scene_motion.h"

namespace codetalker::exporter {

namespace {

struct Box {
  double lo[3], hi[3];
  explicit Box(const std::vector<float>& v) {
    for (int c = 0; c < 3; ++c) lo[c] = HUGE_VAL, hi[c] = -HUGE_VAL;
    for (size_t i = 0; i + 2 < v.size(); i += 3)
      for (int c = 0; c < 3; ++c) lo[c] = std::min(lo[c], double(v[i + size_t(c)])), hi[c] = std::max(hi[c], double(v[i + size_t(c)]));
  }
  double diagonal() const { return std::sqrt(std::pow(hi[0] - lo[0], 2) + std::pow(hi[1] - lo[1], 2) + std::pow(hi[2] - lo[2], 2)); }
};

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// A scene mesh as written, with its own material when it has one the writer can use (a
// textured material needs the mesh's texture coordinates).
SceneMeshInput mesh_input(const io::Scene& scene, const io::SceneMesh& m) {
  SceneMeshInput in;
  in.name = m.name;
  in.base = m.positions;
  in.faces = m.triangles;
  in.source = scene.path + " (mesh " + m.name + ")";
  character_colour(m.name, in.color);
  if (m.material >= 0 && size_t(m.material) < scene.materials.size() &&
      (scene.materials[size_t(m.material)].image < 0 || !m.texcoords.empty())) {
    in.material = m.material;
    in.texcoords = m.texcoords;
  }
  return in;
}

}  // namespace

void character_colour(const std::string& mesh_name, float rgba[4]) {
  const std::string n = lower(mesh_name);
  const float* c;
  static const float eye[4] = {0.9f, 0.9f, 0.88f, 1}, teeth[4] = {0.92f, 0.88f, 0.78f, 1},
                     tongue[4] = {0.75f, 0.4f, 0.4f, 1}, skin[4] = {0.7f, 0.7f, 0.7f, 1};
  if (n.find("eye") != std::string::npos && n.find("lash") == std::string::npos && n.find("brow") == std::string::npos) c = eye;
  else if (n.find("teeth") != std::string::npos || n.find("tooth") != std::string::npos) c = teeth;
  else if (n.find("tongue") != std::string::npos) c = tongue;
  else c = skin;
  std::copy(c, c + 4, rgba);
}

size_t fit_target_mesh(const io::Scene& scene, const retarget::Fit& fit) {
  size_t head = 0;
  bool named = false;
  for (size_t i = 0; i < scene.meshes.size() && !named; ++i)
    if (scene.meshes[i].name == fit.target_mesh) head = i, named = true;
  if (!named) head = io::pick_scene_mesh(scene, "");
  // A fit may have cut the mesh (more vertices), never moved it: its bounding box is the same.
  const Box a(scene.meshes[head].positions), b(fit.target_rest);
  double worst = 0;
  for (int c = 0; c < 3; ++c) worst = std::max({worst, std::abs(a.lo[c] - b.lo[c]), std::abs(a.hi[c] - b.hi[c])});
  if (!(worst <= 1e-3 * b.diagonal()))
    throw FormatError(scene.path, "mesh \"" + scene.meshes[head].name + "\" (" +
                                      std::to_string(scene.meshes[head].num_vertices()) +
                                      " vertices) is not the target of the fit (" +
                                      std::to_string(fit.target_rest.size() / 3) + " vertices of mesh \"" +
                                      fit.target_mesh + "\" of " + fit.target_name + "): another scene or mesh");
  return head;
}

SceneGlbInput retarget_scene_input(const io::Scene& scene, const retarget::Fit& fit, const float* head_frames,
                                   int64_t num_frames, const SceneGlbInput& options) {
  SceneGlbInput out = options;
  out.meshes.clear();
  out.materials = scene.materials;
  out.images = scene.images;
  out.num_frames = num_frames;
  const size_t head = fit_target_mesh(scene, fit);
  const retarget::SceneMotion motion(scene, head, fit.target_rest, retarget::scene_motion_options(fit));
  std::vector<std::vector<float>> clip;
  if (scene.meshes.size() > 1) clip = motion.animate(head_frames, num_frames);
  for (size_t m = 0; m < scene.meshes.size(); ++m) {
    SceneMeshInput mesh = mesh_input(scene, scene.meshes[m]);
    if (m == head) {
      mesh.base = fit.target_rest;
      mesh.faces = fit.target_triangles;
      // The cut's vertices are copies of seam vertices, at their texture coordinates.
      const size_t uncut = mesh.texcoords.size() / 2;
      if (uncut + fit.cut_copies.size() == fit.target_rest.size() / 3 &&
          std::all_of(fit.cut_copies.begin(), fit.cut_copies.end(), [&](int32_t v) { return v >= 0 && size_t(v) < uncut; })) {
        for (int32_t v : fit.cut_copies)
          mesh.texcoords.insert(mesh.texcoords.end(), {mesh.texcoords[size_t(v) * 2], mesh.texcoords[size_t(v) * 2 + 1]});
      } else if (!mesh.texcoords.empty()) {
        mesh.texcoords.clear();
        mesh.material = -1;
      }
      mesh.frames = head_frames;
      out.primary = out.meshes.size();
    } else {
      mesh.frame_data = std::move(clip[m]);
    }
    out.meshes.push_back(std::move(mesh));
  }
  return out;
}

SceneGlbInput rig_scene_input(const io::Scene& scene, size_t rig_mesh, const std::vector<std::string>& names,
                              const float* weights, int64_t num_frames, double fps) {
  if (rig_mesh >= scene.meshes.size())
    throw Error(scene.path + ": rig mesh " + std::to_string(rig_mesh) + " out of range for " +
                std::to_string(scene.meshes.size()) + " meshes");
  const size_t K = names.size();
  std::unordered_map<std::string, size_t> column;
  for (size_t k = 0; k < K; ++k) column.emplace(names[k], k);
  SceneGlbInput out;
  out.materials = scene.materials;
  out.images = scene.images;
  out.num_frames = num_frames;
  out.fps = fps;
  out.primary = rig_mesh;
  for (size_t mi = 0; mi < scene.meshes.size(); ++mi) {
    const io::SceneMesh& m = scene.meshes[mi];
    SceneMeshInput mesh = mesh_input(scene, m);
    if (mi == rig_mesh && m.targets.size() != K)
      throw Error(scene.path + ": mesh " + m.name + " has " + std::to_string(m.targets.size()) + " morph targets, the weights " +
                  std::to_string(K));
    std::vector<long> source(m.targets.size(), -1);  // per target: its column of the weights, or -1
    for (size_t k = 0; k < m.targets.size(); ++k) {
      mesh.targets.push_back(m.targets[k].deltas);
      mesh.target_names.push_back(m.targets[k].name);
      mesh.default_weights.push_back(m.targets[k].default_weight);
      if (mi == rig_mesh) {
        source[k] = long(k);
      } else {
        const auto it = column.find(m.targets[k].name);
        if (it != column.end()) source[k] = long(it->second);
      }
    }
    if (std::any_of(source.begin(), source.end(), [](long s) { return s >= 0; })) {
      // Driven: every weight comes from the clip (0 for a target no solved one names), the
      // defaults are the base (weights 0) as in the solve.
      const size_t Km = source.size();
      mesh.weights.assign(size_t(num_frames) * Km, 0.0f);
      for (int64_t t = 0; t < num_frames; ++t)
        for (size_t k = 0; k < Km; ++k)
          if (source[k] >= 0) mesh.weights[size_t(t) * Km + k] = weights[size_t(t) * K + size_t(source[k])];
      mesh.default_weights.assign(Km, 0.0f);
    }
    out.meshes.push_back(std::move(mesh));
  }
  return out;
}

}  // namespace codetalker::exporter
