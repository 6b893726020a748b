#include "codetalker/io/scene.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "scene_internal.h"

namespace codetalker::io {

namespace {

std::string lower_extension(const std::string& path) {
  const size_t dot = path.rfind('.');
  if (dot == std::string::npos || path.find('/', dot) != std::string::npos) return "";
  std::string ext = path.substr(dot + 1);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

}  // namespace

void transform_scene_mesh(SceneMesh& mesh) {
  const auto& m = mesh.world;
  auto apply = [&](std::vector<float>& v, bool translate) {
    for (size_t i = 0; i + 2 < v.size(); i += 3) {
      const double x = v[i], y = v[i + 1], z = v[i + 2];
      for (int r = 0; r < 3; ++r)
        v[i + r] = static_cast<float>(m[r] * x + m[4 + r] * y + m[8 + r] * z + (translate ? m[12 + r] : 0.0));
    }
  };
  apply(mesh.positions, true);
  for (auto& t : mesh.targets) apply(t.deltas, false);
}

// The image format by its first bytes ("" when none of those glTF allows).
std::string image_mime(const std::vector<uint8_t>& b) {
  auto starts = [&](const char* magic, size_t n, size_t at = 0) { return b.size() >= at + n && std::memcmp(b.data() + at, magic, n) == 0; };
  if (starts("\x89PNG\r\n\x1a\n", 8)) return "image/png";
  if (starts("\xff\xd8\xff", 3)) return "image/jpeg";
  if (starts("\xabKTX 20\xbb\r\n\x1a\n", 12)) return "image/ktx2";
  if (starts("RIFF", 4) && starts("WEBP", 4, 8)) return "image/webp";
  return "";
}

uint64_t image_bytes_left(const Scene& scene) {
  uint64_t kept = 0;
  for (const SceneImage& i : scene.images) kept += i.bytes.size();
  return kept < kMaxSceneImageBytes ? kMaxSceneImageBytes - kept : 0;
}

std::vector<uint8_t> read_beside(const std::string& scene_path, const std::string& file) {
  const size_t slash = scene_path.rfind('/');
  try {
    return read_file((slash == std::string::npos ? std::string() : scene_path.substr(0, slash + 1)) + file, kMaxImageBytes);
  } catch (const Error&) {
    return {};
  }
}

int keep_image(Scene& scene, std::vector<uint8_t> bytes) {
  std::string mime = image_mime(bytes);
  if (mime.empty() || bytes.size() > image_bytes_left(scene)) return -1;
  scene.images.push_back({std::move(mime), std::move(bytes)});
  return static_cast<int>(scene.images.size() - 1);
}

Scene read_scene(const std::string& path) {
  const std::string ext = lower_extension(path);
  if (ext == "gltf" || ext == "glb") {
    const std::vector<uint8_t> bytes = read_file(path, uint64_t(1) << 31);
    return read_gltf_bytes(bytes.data(), bytes.size(), path);
  }
  Scene scene;
  scene.path = path;
  if (ext == "ply" || ext == "obj") {
    Mesh mesh = read_mesh(path);
    SceneMesh m;
    const size_t slash = path.rfind('/');
    m.name = path.substr(slash == std::string::npos ? 0 : slash + 1);
    m.world[0] = m.world[5] = m.world[10] = m.world[15] = 1;
    m.positions = std::move(mesh.vertices);
    m.triangles = std::move(mesh.faces);
    for (float v : m.positions)
      if (!std::isfinite(v)) throw FormatError(path, "a vertex coordinate is not finite (NaN or infinity)");
    if (m.triangles.empty()) throw FormatError(path, "the mesh has no faces");
    scene.meshes.push_back(std::move(m));
    return scene;
  }
  const auto& assimp = assimp_extensions();
  if (std::find(assimp.begin(), assimp.end(), ext) == assimp.end())
    return read_assimp_bytes(nullptr, 0, ext, path);  // refused, naming the formats read
  const std::vector<uint8_t> bytes = read_file(path, uint64_t(1) << 31);
  return read_assimp_bytes(bytes.data(), bytes.size(), ext, path);
}

size_t pick_scene_mesh(const Scene& scene, const std::string& spec) {
  if (scene.meshes.empty()) throw FormatError(scene.path, "the scene has no mesh");
  if (spec.empty()) {
    size_t best = 0;
    for (size_t i = 1; i < scene.meshes.size(); ++i) {
      const auto& a = scene.meshes[i];
      const auto& b = scene.meshes[best];
      if (a.targets.size() > b.targets.size() ||
          (a.targets.size() == b.targets.size() && a.num_vertices() > b.num_vertices()))
        best = i;
    }
    return best;
  }
  for (size_t i = 0; i < scene.meshes.size(); ++i)
    if (scene.meshes[i].name == spec) return i;
  if (std::all_of(spec.begin(), spec.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }) &&
      spec.size() < 9) {
    const size_t i = std::stoul(spec);
    if (i < scene.meshes.size()) return i;
  }
  throw FormatError(scene.path, "no mesh named or numbered \"" + spec + "\"; it has:\n" + describe_scene(scene));
}

std::string describe_scene(const Scene& scene) {
  std::string out;
  for (size_t i = 0; i < scene.meshes.size(); ++i) {
    const auto& m = scene.meshes[i];
    out += "  " + std::to_string(i) + " " + m.name + ": " + std::to_string(m.num_vertices()) + " vertices, " +
           std::to_string(m.num_triangles()) + " triangles, " + std::to_string(m.targets.size()) + " morph targets\n";
  }
  return out;
}

}  // namespace codetalker::io
