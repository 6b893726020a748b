// glTF 2.0 binary of a scene: meshes still or animated by morph targets, one clip
// (include/codetalker/export/gltf_scene.h, docs/EXPORT.md).
#include "codetalker/export/gltf_scene.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include "codetalker/io/error.h"
#include "codetalker/render/renderer.h"
#include "glb_file.h"
#include "morphs.h"

using json = nlohmann::json;

namespace codetalker::exporter {

namespace {

// glTF constants.
constexpr int kFloat = 5126, kUnsignedShort = 5123, kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;
constexpr uint32_t kMagic = 0x46546C67, kJsonChunk = 0x4E4F534A, kBinChunk = 0x004E4942;

const std::string& source_of(const SceneMeshInput& m) { return m.source.empty() ? m.name : m.source; }

void check_mesh(const SceneMeshInput& m, const SceneGlbInput& in) {
  const std::string& name = source_of(m);
  const size_t n = m.base.size();
  if (n == 0) throw FormatError(name, "mesh has no vertices");
  if (n % 3 != 0) throw FormatError(name, "vertex array of " + std::to_string(n) + " floats is not V*3");
  for (float x : m.base)
    if (!std::isfinite(x)) throw FormatError(name, "mesh vertices contain NaN or infinite values");
  const int64_t nv = int64_t(n / 3);
  if (m.faces.empty()) throw FormatError(name, "mesh has no faces (a .ply or .obj with triangles is needed)");
  if (m.faces.size() % 3 != 0)
    throw FormatError(name, "face array of " + std::to_string(m.faces.size()) + " indices is not F*3");
  for (size_t i = 0; i < m.faces.size(); ++i)
    if (m.faces[i] < 0 || m.faces[i] >= nv)
      throw FormatError(name, "face #" + std::to_string(i / 3) + " uses vertex " + std::to_string(m.faces[i]) +
                                  ", out of range for " + std::to_string(nv) + " vertices");
  if (!m.texcoords.empty() && m.texcoords.size() != n / 3 * 2)
    throw Error(name + ": " + std::to_string(m.texcoords.size() / 2) + " texture coordinates for " + std::to_string(n / 3) +
                " vertices");
  for (float x : m.texcoords)
    if (!std::isfinite(x)) throw FormatError(name, "a texture coordinate is NaN or infinite");
  if (m.material < -1 || m.material >= int64_t(in.materials.size()))
    throw Error(name + ": material " + std::to_string(m.material) + " out of range for " +
                std::to_string(in.materials.size()) + " materials");
  if (m.material >= 0 && in.materials[size_t(m.material)].image >= 0 && m.texcoords.empty())
    throw Error(name + ": its material has a texture and the mesh no texture coordinates");
  if (const float* frames = m.motion_frames()) {
    if (!m.targets.empty()) throw Error(name + ": a mesh moves by frames or by given targets, not both");
    if (m.frames == nullptr && m.frame_data.size() != size_t(in.num_frames) * n)
      throw Error(name + ": " + std::to_string(m.frame_data.size()) + " floats of frames for " +
                  std::to_string(in.num_frames) + " frames of " + std::to_string(n));
    const float* end = frames + in.num_frames * int64_t(n);
    for (const float* p = frames; p != end; ++p)
      if (!std::isfinite(*p))
        throw FormatError(in.frames_name, "frame " + std::to_string((p - frames) / int64_t(n)) +
                                              " contains NaN or infinite values");
    return;
  }
  const size_t K = m.targets.size();
  if (m.target_names.size() != K)
    throw Error(name + ": " + std::to_string(K) + " morph targets but " + std::to_string(m.target_names.size()) + " names");
  for (size_t k = 0; k < K; ++k) {
    if (m.targets[k].size() != n)
      throw FormatError(name, "morph target " + m.target_names[k] + " has " + std::to_string(m.targets[k].size()) +
                                  " floats, the mesh " + std::to_string(n));
    for (float x : m.targets[k])
      if (!std::isfinite(x)) throw FormatError(name, "morph target " + m.target_names[k] + " holds NaN or infinite values");
  }
  if (!m.weights.empty() && m.weights.size() != size_t(in.num_frames) * K)
    throw Error(name + ": " + std::to_string(m.weights.size()) + " weights for " + std::to_string(in.num_frames) +
                " frames of " + std::to_string(K) + " targets");
  if (!m.weights.empty() && K == 0) throw Error(name + ": weights without morph targets");
  for (float w : m.weights)
    if (!std::isfinite(w)) throw FormatError(in.frames_name, name + ": a weight is NaN or infinite");
  if (!m.default_weights.empty() && m.default_weights.size() != K)
    throw Error(name + ": " + std::to_string(m.default_weights.size()) + " default weights for " + std::to_string(K) +
                " targets");
}

void check_input(const SceneGlbInput& in) {
  if (in.meshes.empty()) throw Error("a scene needs at least one mesh");
  if (in.num_frames <= 0) throw FormatError(in.frames_name, "animation has no frames");
  if (in.primary >= in.meshes.size())
    throw Error("primary mesh " + std::to_string(in.primary) + " out of range for " + std::to_string(in.meshes.size()));
  for (const SceneMeshInput& m : in.meshes) check_mesh(m, in);
  for (const io::SceneMaterial& m : in.materials)
    if (m.image < -1 || m.image >= int64_t(in.images.size()))
      throw Error("material " + m.name + ": image " + std::to_string(m.image) + " out of range for " +
                  std::to_string(in.images.size()) + " images");
  if (!(in.fps > 0) || !std::isfinite(in.fps)) throw Error("fps must be positive, got " + std::to_string(in.fps));
  if (in.basis < -1)
    throw Error("basis must be -1 (automatic), 0 (one target per frame) or K > 0, got " + std::to_string(in.basis));
  if (in.basis == -1 && !(in.tolerance > 0)) throw Error("tolerance must be positive, got " + std::to_string(in.tolerance));
}

// The binary chunk under construction: 4-byte aligned views.
struct BinWriter {
  std::string bin;
  json views = json::array(), accessors = json::array();

  int add_view(const void* data, size_t bytes, int target) {
    while (bin.size() % 4 != 0) bin.push_back('\0');
    json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
    if (target != 0) v["target"] = target;
    bin.append(static_cast<const char*>(data), bytes);
    views.push_back(v);
    return int(views.size()) - 1;
  }
  int add_accessor(json a) {
    accessors.push_back(std::move(a));
    return int(accessors.size()) - 1;
  }
  // A float accessor of `count` elements of `comps` components, with exact min/max when asked.
  int add_floats(const float* data, int64_t count, int comps, int target, bool bounds) {
    const int view = add_view(data, size_t(count * comps) * sizeof(float), target);
    json a = {{"bufferView", view},
              {"componentType", kFloat},
              {"count", count},
              {"type", comps == 1 ? "SCALAR" : comps == 2 ? "VEC2" : comps == 3 ? "VEC3" : "VEC4"}};
    if (bounds) {
      std::vector<float> lo(size_t(comps), std::numeric_limits<float>::infinity()),
          hi(size_t(comps), -std::numeric_limits<float>::infinity());
      for (int64_t i = 0; i < count; ++i)
        for (int c = 0; c < comps; ++c) {
          lo[size_t(c)] = std::min(lo[size_t(c)], data[i * comps + c]);
          hi[size_t(c)] = std::max(hi[size_t(c)], data[i * comps + c]);
        }
      a["min"] = lo;
      a["max"] = hi;
    }
    return add_accessor(std::move(a));
  }
  int add_indices(const std::vector<int32_t>& faces, int64_t vertices) {
    if (vertices <= 65535) {  // 65535 itself is the primitive-restart value: never an index here
      std::vector<uint16_t> idx(faces.begin(), faces.end());
      const int view = add_view(idx.data(), idx.size() * 2, kElementArrayBuffer);
      return add_accessor({{"bufferView", view}, {"componentType", kUnsignedShort}, {"count", idx.size()}, {"type", "SCALAR"}});
    }
    std::vector<uint32_t> idx(faces.begin(), faces.end());
    const int view = add_view(idx.data(), idx.size() * 4, kElementArrayBuffer);
    return add_accessor({{"bufferView", view}, {"componentType", kUnsignedInt}, {"count", idx.size()}, {"type", "SCALAR"}});
  }
};

void put_u32(std::string& s, uint32_t v) {
  char b[4];
  std::memcpy(b, &v, 4);  // little-endian hosts (x86-64, aarch64)
  s.append(b, 4);
}

// The largest distance of any frame's vertex from the base.
double max_displacement(const float* frames, int64_t T, const std::vector<float>& base) {
  double worst = 0;
  const size_t N = base.size();
  for (int64_t t = 0; t < T; ++t)
    for (size_t i = 0; i < N; i += 3) {
      const float* p = frames + size_t(t) * N + i;
      const double dx = p[0] - base[i], dy = p[1] - base[i + 1], dz = p[2] - base[i + 2];
      worst = std::max(worst, dx * dx + dy * dy + dz * dz);
    }
  return std::sqrt(worst);
}

// What one mesh puts in the file: its morph targets (K × N), names, weights (T × K, or none).
struct MeshMorphs {
  std::vector<float> targets;
  std::vector<std::string> names;
  std::vector<float> weights;
  std::vector<float> defaults;
  int64_t count = 0;
};

}  // namespace

// The character's own materials as glTF, their images embedded in the binary chunk; the
// extensions they use are added to `used`.
void write_materials(const SceneGlbInput& in, BinWriter& w, json& materials, json& textures, json& images,
                     json& samplers, std::vector<std::string>& used) {
  auto use = [&](const char* ext) {
    if (std::find(used.begin(), used.end(), ext) == used.end()) used.push_back(ext);
  };
  std::vector<int> texture_of(in.images.size(), -1);
  for (const io::SceneMaterial& m : in.materials) {
    json pbr = {{"baseColorFactor", m.base_color}, {"metallicFactor", m.metallic}, {"roughnessFactor", m.roughness}};
    if (m.image >= 0) {
      int& texture = texture_of[size_t(m.image)];
      if (texture < 0) {
        const io::SceneImage& image = in.images[size_t(m.image)];
        images.push_back({{"bufferView", w.add_view(image.bytes.data(), image.bytes.size(), 0)}, {"mimeType", image.mime_type}});
        json sampler = {{"wrapS", m.wrap_s}, {"wrapT", m.wrap_t}};
        if (m.mag_filter > 0) sampler["magFilter"] = m.mag_filter;
        if (m.min_filter > 0) sampler["minFilter"] = m.min_filter;
        samplers.push_back(sampler);
        json t = {{"sampler", samplers.size() - 1}};
        // KTX2 and WebP are only sources through their extensions (no PNG/JPEG fallback is had).
        if (image.mime_type == "image/ktx2") t["extensions"] = {{"KHR_texture_basisu", {{"source", images.size() - 1}}}}, use("KHR_texture_basisu");
        else if (image.mime_type == "image/webp") t["extensions"] = {{"EXT_texture_webp", {{"source", images.size() - 1}}}}, use("EXT_texture_webp");
        else t["source"] = images.size() - 1;
        textures.push_back(std::move(t));
        texture = int(textures.size()) - 1;
      }
      json info = {{"index", texture}};
      if (m.uv_transform) {
        info["extensions"] = {{"KHR_texture_transform",
                               {{"offset", m.uv_offset}, {"scale", m.uv_scale}, {"rotation", m.uv_rotation}}}};
        use("KHR_texture_transform");
      }
      pbr["baseColorTexture"] = std::move(info);
    }
    json mj = {{"pbrMetallicRoughness", std::move(pbr)}, {"emissiveFactor", m.emissive}, {"doubleSided", m.double_sided},
               {"alphaMode", m.alpha_mode}};
    if (!m.name.empty()) mj["name"] = m.name;
    if (m.alpha_mode == "MASK") mj["alphaCutoff"] = m.alpha_cutoff;
    materials.push_back(std::move(mj));
  }
}

std::string scene_glb_bytes(const SceneGlbInput& in, SceneGlbStats* stats) {
  const auto t0 = std::chrono::steady_clock::now();
  check_input(in);
  const int64_t T = in.num_frames;
  SceneGlbStats s;
  s.frames = T;
  s.face_size = detail::bbox_diagonal(in.meshes[in.primary].base);
  s.one_per_frame = in.basis == 0;
  // A face of zero size (one point): any error is relative to 1 unit instead.
  const double tolerance_abs = in.tolerance * (s.face_size > 0 ? s.face_size : 1.0);

  BinWriter w;
  std::vector<float> times(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) times[size_t(t)] = float(double(t) / in.fps);
  int input = -1;  // the frame times, written once when a mesh is animated
  json nodes = json::array(), meshes = json::array(), materials = json::array(), channels = json::array(),
       samplers = json::array(), textures = json::array(), images = json::array(), texture_samplers = json::array();
  std::vector<std::string> extensions;
  write_materials(in, w, materials, textures, images, texture_samplers, extensions);
  bool by_frames = false, by_targets = false;
  for (size_t mi = 0; mi < in.meshes.size(); ++mi) {
    const SceneMeshInput& m = in.meshes[mi];
    const int64_t N = int64_t(m.base.size()), V = N / 3;
    SceneGlbStats::Mesh ms;
    ms.name = m.name;
    ms.vertices = V;
    ms.triangles = int64_t(m.faces.size() / 3);
    MeshMorphs mm;
    if (const float* frames = m.motion_frames()) {
      const detail::Motion motion{frames, T, m.base, in.basis};
      const double moved = max_displacement(frames, T, m.base);
      if (mi == in.primary || moved > tolerance_abs) {
        detail::Morphs d = detail::morph_targets(motion, tolerance_abs);
        ms.max_error = detail::max_vertex_error(motion, d);
        mm.count = d.count;
        mm.targets = std::move(d.targets);
        mm.weights = std::move(d.weights);
        for (int64_t k = 0; k < d.count; ++k) {
          char name[32];
          std::snprintf(name, sizeof name, in.basis == 0 ? "frame%05lld" : "pc%03lld", static_cast<long long>(k));
          mm.names.push_back(name);
        }
        by_frames = true;
      } else {
        ms.max_error = moved;  // written still: the base is the error
      }
    } else {
      mm.count = int64_t(m.targets.size());
      for (const std::vector<float>& d : m.targets) mm.targets.insert(mm.targets.end(), d.begin(), d.end());
      mm.names = m.target_names;
      mm.weights = m.weights;
      mm.defaults = m.default_weights;
      by_targets = by_targets || !m.weights.empty();
    }
    if (mm.defaults.empty()) mm.defaults.assign(size_t(mm.count), 0.0f);
    ms.targets = mm.count;
    ms.animated = !mm.weights.empty();
    s.max_error = std::max(s.max_error, ms.max_error);

    json attributes;
    attributes["POSITION"] = w.add_floats(m.base.data(), V, 3, kArrayBuffer, true);
    std::vector<float> normals(static_cast<size_t>(N));
    render::vertex_normals(m.base.data(), V, m.faces, normals.data());
    attributes["NORMAL"] = w.add_floats(normals.data(), V, 3, kArrayBuffer, false);
    if (!m.texcoords.empty()) attributes["TEXCOORD_0"] = w.add_floats(m.texcoords.data(), V, 2, kArrayBuffer, false);
    if (m.material < 0) {
      materials.push_back({{"name", m.name},
                           {"pbrMetallicRoughness",
                            {{"baseColorFactor", {m.color[0], m.color[1], m.color[2], m.color[3]}},
                             {"metallicFactor", 0.0},
                             {"roughnessFactor", 0.6}}},
                           {"doubleSided", true}});
    }
    const size_t material = m.material >= 0 ? size_t(m.material) : materials.size() - 1;
    json primitive = {{"attributes", attributes}, {"indices", w.add_indices(m.faces, V)}, {"material", material}, {"mode", 4}};
    json mesh = {{"name", m.name}};
    if (mm.count > 0) {
      json targets = json::array();
      for (int64_t k = 0; k < mm.count; ++k)
        targets.push_back({{"POSITION", w.add_floats(mm.targets.data() + k * N, V, 3, kArrayBuffer, true)}});
      primitive["targets"] = std::move(targets);
      mesh["weights"] = std::vector<double>(mm.defaults.begin(), mm.defaults.end());
      mesh["extras"] = {{"targetNames", mm.names}};
    }
    mesh["primitives"] = json::array({primitive});
    meshes.push_back(std::move(mesh));
    nodes.push_back({{"name", m.name}, {"mesh", mi}});
    if (ms.animated) {
      if (input < 0) input = w.add_floats(times.data(), T, 1, 0, true);
      const int output = w.add_floats(mm.weights.data(), T * mm.count, 1, 0, false);
      channels.push_back({{"sampler", samplers.size()}, {"target", {{"node", mi}, {"path", "weights"}}}});
      samplers.push_back({{"input", input},
                          {"output", output},
                          {"interpolation", in.interpolation == Interpolation::Step ? "STEP" : "LINEAR"}});
    }
    s.meshes.push_back(std::move(ms));
  }

  json extras = {{"fps", in.fps},
                 {"frames", T},
                 {"morph", by_frames ? (in.basis == 0 ? "frames" : "pca") : by_targets ? "targets" : "none"},
                 {"max_error", s.max_error},
                 {"face_size", s.face_size}};
  if (!in.audio_uri.empty()) extras["audio"] = in.audio_uri;
  json doc;
  doc["asset"] = {{"version", "2.0"}, {"generator", std::string("codetalker ") + CODETALKER_VERSION}};
  doc["scene"] = 0;
  std::vector<size_t> roots(in.meshes.size());
  for (size_t i = 0; i < roots.size(); ++i) roots[i] = i;
  doc["scenes"] = json::array({{{"name", "codetalker"}, {"nodes", roots}, {"extras", extras}}});
  doc["nodes"] = std::move(nodes);
  doc["meshes"] = std::move(meshes);
  doc["materials"] = std::move(materials);
  if (!images.empty()) {
    doc["images"] = std::move(images);
    doc["textures"] = std::move(textures);
    doc["samplers"] = std::move(texture_samplers);
  }
  if (!extensions.empty()) doc["extensionsUsed"] = extensions;
  if (!channels.empty())
    doc["animations"] = json::array({{{"name", "speech"}, {"channels", std::move(channels)}, {"samplers", std::move(samplers)}}});
  while (w.bin.size() % 4 != 0) w.bin.push_back('\0');
  doc["accessors"] = std::move(w.accessors);
  doc["bufferViews"] = std::move(w.views);
  doc["buffers"] = json::array({{{"byteLength", w.bin.size()}}});
  doc["extras"] = extras;

  std::string text = doc.dump();
  while (text.size() % 4 != 0) text.push_back(' ');
  const uint64_t total = 12 + 8 + text.size() + 8 + w.bin.size();
  if (total > std::numeric_limits<uint32_t>::max())
    throw FormatError(in.frames_name, "the .glb would be " + std::to_string(total >> 20) +
                                          " MiB, over glTF's 4 GiB limit: use fewer morph targets (--basis)");
  std::string out;
  out.reserve(size_t(total));
  put_u32(out, kMagic);
  put_u32(out, 2);
  put_u32(out, uint32_t(total));
  put_u32(out, uint32_t(text.size()));
  put_u32(out, kJsonChunk);
  out += text;
  put_u32(out, uint32_t(w.bin.size()));
  put_u32(out, kBinChunk);
  out += w.bin;
  s.bytes = out.size();
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (stats) *stats = s;
  return out;
}

SceneGlbStats write_scene_glb(const SceneGlbInput& in, const std::string& out_path, const std::string& audio_path) {
  SceneGlbStats s;
  detail::write_glb_with_audio(out_path, audio_path, [&](const std::string& audio_uri) {
    if (audio_uri.empty()) return scene_glb_bytes(in, &s);
    SceneGlbInput with_audio = in;
    with_audio.audio_uri = audio_uri;
    return scene_glb_bytes(with_audio, &s);
  });
  return s;
}

std::string describe(const SceneGlbStats& s, const std::string& out_path) {
  int64_t vertices = 0, targets = 0, animated = 0;
  for (const auto& m : s.meshes) vertices += m.vertices, targets += m.targets, animated += m.animated;
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "wrote %s: %zu meshes (%lld animated), %lld frames, %lld vertices, %lld morph targets, max vertex error "
                "%.3g (%.3g of the head's size %.4g), %.2f MB in %.2f s",
                out_path.c_str(), s.meshes.size(), static_cast<long long>(animated), static_cast<long long>(s.frames),
                static_cast<long long>(vertices), static_cast<long long>(targets), s.max_error,
                s.face_size > 0 ? s.max_error / s.face_size : 0.0, s.face_size, double(s.bytes) / 1e6, s.seconds);
  std::string out = buf;
  for (const auto& m : s.meshes) {
    std::snprintf(buf, sizeof buf, "\n  %s: %lld vertices, %lld triangles, %lld morph targets, %s", m.name.c_str(),
                  static_cast<long long>(m.vertices), static_cast<long long>(m.triangles),
                  static_cast<long long>(m.targets), m.animated ? "animated" : "still");
    out += buf;
  }
  return out;
}

}  // namespace codetalker::exporter
