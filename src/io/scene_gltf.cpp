// glTF 2.0 scenes through tinygltf. tinygltf 2.7 (Debian's) parses the JSON and loads the
// buffers; what it does not do is done here: EXT_meshopt_compression (bufferViews decoded
// with meshoptimizer, their uncompressed "fallback" buffers, which hold no bytes, replaced
// before tinygltf sees them), KHR_mesh_quantization (integer and normalized attributes),
// KHR_draco_mesh_compression (Draco), and every bound tinygltf leaves to its caller
// (bufferView and accessor ranges, index ranges). Materials and images are read here from
// the JSON (tinygltf is not given them: it cannot load KTX2 images).
#include <tiny_gltf.h>

#include <draco/compression/decode.h>
#include <meshoptimizer.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/reading.h"
#include "codetalker/io/scene.h"
#include "scene_internal.h"

namespace codetalker::io {

namespace {

using nlohmann::json;
constexpr uint32_t kGlbMagic = 0x46546C67, kChunkJson = 0x4E4F534A, kChunkBin = 0x004E4942;
constexpr size_t kMaxElements = size_t(1) << 27;  // vertices or indices of one accessor
constexpr size_t kMaxDecodedBytes = size_t(1) << 28;  // all meshopt-decoded bufferViews of one file
constexpr size_t kMaxMaterials = 4096;

uint32_t le32(const uint8_t* p) { return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24; }
void put32(std::vector<uint8_t>& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
}

// RFC 4648 base64 (a data URI's payload); false on a character outside the alphabet.
bool base64_decode(const std::string& text, size_t from, std::vector<uint8_t>* out) {
  uint32_t acc = 0;
  int bits = 0;
  for (size_t i = from; i < text.size(); ++i) {
    const char c = text[i];
    int v;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+' || c == '-') v = 62;
    else if (c == '/' || c == '_') v = 63;
    else if (c == '=') break;
    else return false;
    acc = (acc << 6) | uint32_t(v);
    bits += 6;
    if (bits >= 8) bits -= 8, out->push_back(static_cast<uint8_t>(acc >> bits));
  }
  return true;
}

// The JSON tinygltf is given: textures, materials, animations and skins dropped (not needed,
// and KTX2 images would fail to load), meshopt fallback buffers given one placeholder byte.
std::string patch_json(json& j, bool binary, std::vector<bool>* placeholder) {
  for (const char* key : {"images", "textures", "samplers", "materials", "animations", "skins"}) j.erase(key);
  if (j.contains("meshes") && j["meshes"].is_array())
    for (auto& m : j["meshes"])
      if (m.is_object() && m.contains("primitives") && m["primitives"].is_array())
        for (auto& p : m["primitives"])
          if (p.is_object()) {
            p.erase("material");
            // Draco primitives' accessors have no bufferView, which tinygltf (built without
            // Draco) refuses for indices: the indices come from the Draco stream anyway.
            if (p.contains("extensions") && p["extensions"].is_object() && p["extensions"].contains("KHR_draco_mesh_compression"))
              p.erase("indices");
          }
  if (j.contains("buffers") && j["buffers"].is_array()) {
    auto& buffers = j["buffers"];
    placeholder->assign(buffers.size(), false);
    for (size_t i = 0; i < buffers.size(); ++i) {
      auto& b = buffers[i];
      if (!b.is_object()) continue;
      const bool fallback = b.contains("extensions") && b["extensions"].is_object() &&
                            b["extensions"].contains("EXT_meshopt_compression");
      const bool no_uri = !b.contains("uri");
      if (fallback || (no_uri && (!binary || i > 0))) {
        b = json{{"byteLength", 1}, {"uri", "data:application/octet-stream;base64,AA=="}};
        (*placeholder)[i] = true;
      }
    }
  }
  return j.dump();
}

// Reads one glTF file's model and its meshes in world space.
class GltfReader {
 public:
  GltfReader(const std::string& name) : name_(name) {}

  Scene read(const uint8_t* data, size_t size) {
    load(data, size);
    Scene scene;
    scene.path = name_;
    std::vector<int> roots;
    if (!model_.scenes.empty()) {
      const int s = model_.defaultScene >= 0 ? model_.defaultScene : 0;
      if (s >= static_cast<int>(model_.scenes.size())) fail("scene " + std::to_string(s) + " does not exist");
      roots = model_.scenes[static_cast<size_t>(s)].nodes;
    } else {
      std::vector<bool> child(model_.nodes.size(), false);
      for (const auto& n : model_.nodes)
        for (int c : n.children)
          if (c >= 0 && c < static_cast<int>(child.size())) child[static_cast<size_t>(c)] = true;
      for (size_t i = 0; i < child.size(); ++i)
        if (!child[i]) roots.push_back(static_cast<int>(i));
    }
    std::vector<bool> seen(model_.nodes.size(), false);
    for (int r : roots) visit(r, identity_matrix(), "", seen, scene, 0);
    if (scene.meshes.empty()) fail("no node of the scene has a mesh with triangles");
    read_materials(scene);
    return scene;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { throw FormatError(name_, what); }

  void load(const uint8_t* data, size_t size) {
    json j;
    std::vector<uint8_t> bin;
    const bool binary = size >= 12 && le32(data) == kGlbMagic;
    try {
      if (binary) {
        if (size < 20) fail("GLB shorter than its header");
        const uint32_t total = le32(data + 8), json_len = le32(data + 12);
        if (total > size) fail("GLB header states " + std::to_string(total) + " bytes, the file has " + std::to_string(size));
        if (total < 20) fail("GLB header states " + std::to_string(total) + " bytes, less than its own header and first chunk's");
        if (le32(data + 16) != kChunkJson || json_len > total - 20) fail("GLB's first chunk is not a JSON chunk that fits");
        j = json::parse(data + 20, data + 20 + json_len);
        size_t at = 20 + ((json_len + 3) & ~size_t(3));
        if (at + 8 <= total && le32(data + at + 4) == kChunkBin) {
          const uint32_t bin_len = le32(data + at);
          if (bin_len > total - at - 8) fail("GLB's BIN chunk runs past the end of the file");
          bin.assign(data + at + 8, data + at + 8 + bin_len);
        }
      } else {
        j = json::parse(data, data + size);
      }
    } catch (const json::exception& e) {
      fail(std::string("not valid glTF JSON: ") + e.what());
    }
    if (!j.is_object()) fail("not a glTF JSON object");
    for (const char* key : {"materials", "textures", "images", "samplers"})
      if (j.contains(key) && j[key].is_array()) look_[key] = j[key];
    if (j.contains("meshes") && j["meshes"].is_array())
      for (const auto& m : j["meshes"]) {
        primitive_materials_.emplace_back();
        if (m.is_object() && m.contains("primitives") && m["primitives"].is_array())
          for (const auto& p : m["primitives"]) primitive_materials_.back().push_back(index_of(p, "material"));
      }
    const std::string text = patch_json(j, binary, &placeholder_);
    tinygltf::TinyGLTF loader;
    std::string err, warn;
    const std::string base = name_.find('/') == std::string::npos ? "." : name_.substr(0, name_.rfind('/'));
    bool ok;
    if (binary) {
      std::vector<uint8_t> glb;  // the same GLB with the patched JSON chunk
      std::string padded = text;
      while (padded.size() % 4) padded.push_back(' ');
      const size_t total = 12 + 8 + padded.size() + (bin.empty() ? 0 : 8 + ((bin.size() + 3) & ~size_t(3)));
      put32(glb, kGlbMagic), put32(glb, 2), put32(glb, static_cast<uint32_t>(total));
      put32(glb, static_cast<uint32_t>(padded.size())), put32(glb, kChunkJson);
      glb.insert(glb.end(), padded.begin(), padded.end());
      if (!bin.empty()) {
        put32(glb, static_cast<uint32_t>((bin.size() + 3) & ~size_t(3))), put32(glb, kChunkBin);
        glb.insert(glb.end(), bin.begin(), bin.end());
        glb.resize(total, 0);
      }
      ok = loader.LoadBinaryFromMemory(&model_, &err, &warn, glb.data(), static_cast<unsigned>(glb.size()), base);
    } else {
      ok = loader.LoadASCIIFromString(&model_, &err, &warn, text.data(), static_cast<unsigned>(text.size()), base);
    }
    if (!ok) {
      while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
      fail("not a glTF 2.0 file tinygltf can read: " + err);
    }
    placeholder_.resize(model_.buffers.size(), false);
  }

  static std::array<double, 16> identity_matrix() {
    std::array<double, 16> m{};
    m[0] = m[5] = m[10] = m[15] = 1;
    return m;
  }
  static std::array<double, 16> multiply(const std::array<double, 16>& a, const std::array<double, 16>& b) {
    std::array<double, 16> c{};
    for (int col = 0; col < 4; ++col)
      for (int row = 0; row < 4; ++row) {
        double s = 0;
        for (int k = 0; k < 4; ++k) s += a[k * 4 + row] * b[col * 4 + k];
        c[col * 4 + row] = s;
      }
    return c;
  }
  std::array<double, 16> local_matrix(const tinygltf::Node& n) const {
    std::array<double, 16> m = identity_matrix();
    if (n.matrix.size() == 16) {
      std::copy(n.matrix.begin(), n.matrix.end(), m.begin());
      return m;
    }
    double t[3] = {0, 0, 0}, s[3] = {1, 1, 1}, q[4] = {0, 0, 0, 1};
    if (n.translation.size() == 3) std::copy(n.translation.begin(), n.translation.end(), t);
    if (n.scale.size() == 3) std::copy(n.scale.begin(), n.scale.end(), s);
    if (n.rotation.size() == 4) std::copy(n.rotation.begin(), n.rotation.end(), q);
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    const double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w),   // column 0
                         2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w),   // column 1
                         2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)};  // column 2
    for (int col = 0; col < 3; ++col)
      for (int row = 0; row < 3; ++row) m[col * 4 + row] = r[col * 3 + row] * s[col];
    for (int row = 0; row < 3; ++row) m[12 + row] = t[row];
    return m;
  }

  // `named`: the nearest named ancestor's name (gltfpack moves meshes onto unnamed child nodes).
  void visit(int index, const std::array<double, 16>& parent, const std::string& named, std::vector<bool>& seen,
             Scene& scene, int depth) {
    if (depth > 256) fail("node hierarchy deeper than 256 levels");
    if (index < 0 || index >= static_cast<int>(model_.nodes.size())) fail("node " + std::to_string(index) + " does not exist");
    if (seen[static_cast<size_t>(index)]) fail("node " + std::to_string(index) + " appears twice in the hierarchy");
    seen[static_cast<size_t>(index)] = true;
    const tinygltf::Node& node = model_.nodes[static_cast<size_t>(index)];
    const auto world = multiply(parent, local_matrix(node));
    if (node.mesh >= 0) {
      SceneMesh m = read_mesh(node.mesh);
      if (!m.triangles.empty()) {
        m.node = index;
        if (m.name.empty()) m.name = node.name.empty() ? named : node.name;
        if (m.name.empty()) m.name = "mesh_" + std::to_string(node.mesh);
        m.world = world;
        transform_scene_mesh(m);
        scene.meshes.push_back(std::move(m));
      }
    }
    for (int c : node.children) visit(c, world, node.name.empty() ? named : node.name, seen, scene, depth + 1);
  }

  // The bytes of one bufferView, decoded when meshopt-compressed (cached).
  const std::vector<uint8_t>& view_bytes(int index) {
    auto it = views_.find(index);
    if (it != views_.end()) return it->second;
    if (index < 0 || index >= static_cast<int>(model_.bufferViews.size()))
      fail("bufferView " + std::to_string(index) + " does not exist");
    const tinygltf::BufferView& bv = model_.bufferViews[static_cast<size_t>(index)];
    const std::string what = "bufferView " + std::to_string(index);
    std::vector<uint8_t> out;
    auto ext = bv.extensions.find("EXT_meshopt_compression");
    if (ext != bv.extensions.end()) {
      const tinygltf::Value& e = ext->second;
      auto num = [&](const char* key, bool required) -> size_t {
        if (!e.Has(key)) {
          if (required) fail(what + ": EXT_meshopt_compression lacks " + key);
          return 0;
        }
        const double v = e.Get(key).GetNumberAsDouble();
        if (!(v >= 0 && v < 4e9)) fail(what + ": EXT_meshopt_compression " + key + " out of range");
        return static_cast<size_t>(v);
      };
      const size_t buffer = num("buffer", true), offset = num("byteOffset", false), length = num("byteLength", true);
      const size_t stride = num("byteStride", true), count = num("count", true);
      const std::string mode = e.Has("mode") ? e.Get("mode").Get<std::string>() : "";
      const std::string filter = e.Has("filter") ? e.Get("filter").Get<std::string>() : "NONE";
      const auto& src = source_bytes(buffer, offset, length, what);
      if (bv.byteLength > kMaxDecodedBytes - decoded_bytes_)
        fail(what + ": decoded meshopt data would exceed " + std::to_string(kMaxDecodedBytes >> 20) + " MiB");
      decoded_bytes_ += bv.byteLength;
      if (stride == 0 || stride > 256 || count > kMaxElements || count * stride > bv.byteLength)
        fail(what + ": EXT_meshopt_compression count " + std::to_string(count) + " x byteStride " +
             std::to_string(stride) + " does not fit its byteLength " + std::to_string(bv.byteLength));
      out.resize(count * stride);
      int rc = -1;
      if (mode == "ATTRIBUTES") {
        if (stride % 4) fail(what + ": meshopt ATTRIBUTES byteStride must be a multiple of 4");
        rc = meshopt_decodeVertexBuffer(out.data(), count, stride, src.data() + offset, length);
      } else if (mode == "TRIANGLES" || mode == "INDICES") {
        if (stride != 2 && stride != 4) fail(what + ": meshopt index byteStride must be 2 or 4");
        if (mode == "TRIANGLES" && count % 3) fail(what + ": meshopt TRIANGLES count is not a multiple of 3");
        rc = mode == "TRIANGLES" ? meshopt_decodeIndexBuffer(out.data(), count, stride, src.data() + offset, length)
                                 : meshopt_decodeIndexSequence(out.data(), count, stride, src.data() + offset, length);
      } else {
        fail(what + ": unknown EXT_meshopt_compression mode \"" + mode + "\"");
      }
      if (rc != 0) fail(what + ": corrupt EXT_meshopt_compression stream (meshopt error " + std::to_string(rc) + ")");
      if (filter == "OCTAHEDRAL") {
        if (stride != 4 && stride != 8) fail(what + ": OCTAHEDRAL filter needs byteStride 4 or 8");
        meshopt_decodeFilterOct(out.data(), count, stride);
      } else if (filter == "QUATERNION") {
        if (stride != 8) fail(what + ": QUATERNION filter needs byteStride 8");
        meshopt_decodeFilterQuat(out.data(), count, stride);
      } else if (filter == "EXPONENTIAL") {
        if (stride % 4) fail(what + ": EXPONENTIAL filter needs a byteStride multiple of 4");
        meshopt_decodeFilterExp(out.data(), count, stride);
      } else if (filter != "NONE") {
        fail(what + ": unknown EXT_meshopt_compression filter \"" + filter + "\"");
      }
      out.resize(bv.byteLength, 0);
    } else {
      const auto& src = source_bytes(static_cast<size_t>(std::max(bv.buffer, 0)), bv.byteOffset, bv.byteLength, what);
      out.assign(src.begin() + static_cast<std::ptrdiff_t>(bv.byteOffset),
                 src.begin() + static_cast<std::ptrdiff_t>(bv.byteOffset + bv.byteLength));
    }
    return views_.emplace(index, std::move(out)).first->second;
  }

  const std::vector<uint8_t>& source_bytes(size_t buffer, size_t offset, size_t length, const std::string& what) {
    if (buffer >= model_.buffers.size()) fail(what + ": buffer " + std::to_string(buffer) + " does not exist");
    if (placeholder_[buffer]) fail(what + ": lies in buffer " + std::to_string(buffer) + ", which holds no data (a meshopt fallback)");
    const auto& data = model_.buffers[buffer].data;
    if (offset > data.size() || length > data.size() - offset)
      fail(what + ": bytes [" + std::to_string(offset) + ", " + std::to_string(offset + length) + ") outside buffer " +
           std::to_string(buffer) + " of " + std::to_string(data.size()) + " bytes");
    return data;
  }

  static double component(const uint8_t* p, int type, bool normalized) {
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_BYTE: { int8_t v; std::memcpy(&v, p, 1); return normalized ? std::max(v / 127.0, -1.0) : v; }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return normalized ? p[0] / 255.0 : p[0];
      case TINYGLTF_COMPONENT_TYPE_SHORT: { int16_t v; std::memcpy(&v, p, 2); return normalized ? std::max(v / 32767.0, -1.0) : v; }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: { uint16_t v; std::memcpy(&v, p, 2); return normalized ? v / 65535.0 : v; }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: { uint32_t v; std::memcpy(&v, p, 4); return v; }
      case TINYGLTF_COMPONENT_TYPE_FLOAT: { float v; std::memcpy(&v, p, 4); return v; }
      default: return 0;
    }
  }

  // An accessor as doubles, `width` components per element (checked), bounds checked.
  std::vector<double> accessor(int index, int width, const std::string& role) {
    const std::string what = role + " accessor " + std::to_string(index);
    if (index < 0 || index >= static_cast<int>(model_.accessors.size())) fail(what + " does not exist");
    const tinygltf::Accessor& a = model_.accessors[static_cast<size_t>(index)];
    const int comps = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
    const int csize = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(a.componentType));
    if (comps != width) fail(what + ": has " + std::to_string(comps) + " components, expected " + std::to_string(width));
    if (csize <= 0 || a.componentType == TINYGLTF_COMPONENT_TYPE_DOUBLE) fail(what + ": unsupported componentType " + std::to_string(a.componentType));
    if (a.sparse.isSparse) fail(what + ": sparse accessors are not supported");
    if (a.count > kMaxElements) fail(what + ": count " + std::to_string(a.count) + " is too large");
    if (a.bufferView < 0) fail(what + ": has no bufferView");
    const auto& bytes = view_bytes(a.bufferView);
    const size_t stride = model_.bufferViews[static_cast<size_t>(a.bufferView)].byteStride
                              ? model_.bufferViews[static_cast<size_t>(a.bufferView)].byteStride
                              : static_cast<size_t>(comps * csize);
    const size_t elem = static_cast<size_t>(comps * csize);
    if (a.count > 0 && (a.byteOffset > bytes.size() || stride < elem ||
                        (a.count - 1) > (bytes.size() - a.byteOffset - std::min(elem, bytes.size() - a.byteOffset)) / stride ||
                        a.byteOffset + elem > bytes.size()))
      fail(what + ": " + std::to_string(a.count) + " elements do not fit bufferView " + std::to_string(a.bufferView) +
           " (" + std::to_string(bytes.size()) + " bytes)");
    std::vector<double> out(a.count * static_cast<size_t>(comps));
    for (size_t i = 0; i < a.count; ++i)
      for (int c = 0; c < comps; ++c)
        out[i * comps + c] = component(bytes.data() + a.byteOffset + i * stride + c * csize, a.componentType, a.normalized);
    return out;
  }

  SceneMesh read_mesh(int index) {
    if (index >= static_cast<int>(model_.meshes.size())) fail("mesh " + std::to_string(index) + " does not exist");
    const tinygltf::Mesh& mesh = model_.meshes[static_cast<size_t>(index)];
    SceneMesh out;
    out.mesh = index;
    out.name = mesh.name;
    size_t num_targets = 0;
    bool with_uv = false;
    for (size_t p = 0; p < mesh.primitives.size(); ++p) {
      const tinygltf::Primitive& prim = mesh.primitives[p];
      const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
      if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP && mode != TINYGLTF_MODE_TRIANGLE_FAN) continue;
      const std::string where = "mesh " + std::to_string(index) + " primitive " + std::to_string(p);
      auto pos = prim.attributes.find("POSITION");
      if (pos == prim.attributes.end()) fail(where + ": no POSITION attribute");
      std::vector<double> positions, uv;
      std::vector<int64_t> indices;
      if (prim.extensions.count("KHR_draco_mesh_compression")) {
        if (!prim.targets.empty()) fail(where + ": morph targets on a Draco-compressed primitive are not supported");
        decode_draco(prim, where, &positions, &indices, &uv);
      } else {
        positions = accessor(pos->second, 3, where + " POSITION");
        auto tex = prim.attributes.find("TEXCOORD_0");
        if (tex != prim.attributes.end()) uv = accessor(tex->second, 2, where + " TEXCOORD_0");
        if (prim.indices >= 0) {
          for (double v : accessor(prim.indices, 1, where + " indices")) indices.push_back(static_cast<int64_t>(v));
        } else {
          for (size_t i = 0; i < positions.size() / 3; ++i) indices.push_back(static_cast<int64_t>(i));
        }
      }
      const int64_t nv = static_cast<int64_t>(positions.size() / 3), base = out.num_vertices();
      for (double v : positions)
        if (!std::isfinite(v)) fail(where + ": POSITION has a value that is not finite");
      std::vector<int64_t> tri = triangulate(indices, mode);
      for (int64_t v : tri) {
        if (v < 0 || v >= nv) fail(where + ": index " + std::to_string(v) + " outside [0, " + std::to_string(nv) + ")");
      }
      for (size_t t = 0; t + 2 < tri.size(); t += 3) {
        if (tri[t] == tri[t + 1] || tri[t + 1] == tri[t + 2] || tri[t] == tri[t + 2]) continue;  // degenerate (strips)
        for (int k = 0; k < 3; ++k) out.triangles.push_back(static_cast<int32_t>(base + tri[t + k]));
      }
      if (base + nv > static_cast<int64_t>(kMaxElements)) fail(where + ": too many vertices");
      if (p > 0 && !out.positions.empty() && prim.targets.size() != num_targets)
        fail(where + ": has " + std::to_string(prim.targets.size()) + " morph targets, the mesh's first primitive " +
             std::to_string(num_targets));
      if (out.positions.empty()) {
        num_targets = prim.targets.size();
        out.targets.resize(num_targets);
        const auto& materials = index < static_cast<int>(primitive_materials_.size()) ? primitive_materials_[size_t(index)]
                                                                                       : std::vector<int>();
        out.material = p < materials.size() ? materials[p] : -1;
        with_uv = true;
      }
      // Texture coordinates only when every primitive has them (finite).
      with_uv = with_uv && uv.size() / 2 == positions.size() / 3 &&
                std::all_of(uv.begin(), uv.end(), [](double v) { return std::isfinite(v); });
      if (with_uv) for (double v : uv) out.texcoords.push_back(static_cast<float>(v));
      for (size_t t = 0; t < prim.targets.size(); ++t) {
        auto tp = prim.targets[t].find("POSITION");
        std::vector<double> d = tp == prim.targets[t].end() ? std::vector<double>(positions.size(), 0.0)
                                                             : accessor(tp->second, 3, where + " target " + std::to_string(t));
        if (d.size() != positions.size()) fail(where + " target " + std::to_string(t) + ": count differs from POSITION's");
        auto& deltas = out.targets[t].deltas;
        deltas.resize(static_cast<size_t>(base) * 3, 0.f);
        for (double v : d) deltas.push_back(std::isfinite(v) ? static_cast<float>(v) : 0.f);
      }
      for (double v : positions) out.positions.push_back(static_cast<float>(v));
    }
    for (auto& t : out.targets) t.deltas.resize(out.positions.size(), 0.f);
    if (!with_uv) out.texcoords.clear();
    // Names and default weights.
    const tinygltf::Value* names = mesh.extras.Has("targetNames") ? &mesh.extras.Get("targetNames") : nullptr;
    for (size_t t = 0; t < out.targets.size(); ++t) {
      if (names && names->IsArray() && t < names->ArrayLen() && names->Get(static_cast<int>(t)).IsString())
        out.targets[t].name = names->Get(static_cast<int>(t)).Get<std::string>();
      if (out.targets[t].name.empty()) out.targets[t].name = "target_" + std::to_string(t);
      if (t < mesh.weights.size() && std::isfinite(mesh.weights[t])) out.targets[t].default_weight = static_cast<float>(mesh.weights[t]);
    }
    return out;
  }

  std::vector<int64_t> triangulate(const std::vector<int64_t>& idx, int mode) const {
    if (mode == TINYGLTF_MODE_TRIANGLES) {
      std::vector<int64_t> t(idx.begin(), idx.begin() + static_cast<std::ptrdiff_t>(idx.size() - idx.size() % 3));
      return t;
    }
    std::vector<int64_t> t;
    for (size_t i = 2; i < idx.size(); ++i) {
      if (mode == TINYGLTF_MODE_TRIANGLE_FAN) t.insert(t.end(), {idx[0], idx[i - 1], idx[i]});
      else if (i % 2 == 0) t.insert(t.end(), {idx[i - 2], idx[i - 1], idx[i]});
      else t.insert(t.end(), {idx[i - 1], idx[i - 2], idx[i]});
    }
    return t;
  }

  void decode_draco(const tinygltf::Primitive& prim, const std::string& where, std::vector<double>* positions,
                    std::vector<int64_t>* indices, std::vector<double>* uv) {
    const tinygltf::Value& e = prim.extensions.at("KHR_draco_mesh_compression");
    if (!e.Has("bufferView") || !e.Has("attributes") || !e.Get("attributes").Has("POSITION"))
      fail(where + ": KHR_draco_mesh_compression lacks bufferView or attributes.POSITION");
    const auto& bytes = view_bytes(e.Get("bufferView").GetNumberAsInt());
    draco::DecoderBuffer buffer;
    buffer.Init(reinterpret_cast<const char*>(bytes.data()), bytes.size());
    draco::Decoder decoder;
    auto result = decoder.DecodeMeshFromBuffer(&buffer);
    if (!result.ok()) fail(where + ": corrupt Draco stream (" + result.status().error_msg_string() + ")");
    const std::unique_ptr<draco::Mesh> mesh = std::move(result).value();
    const draco::PointAttribute* attr = mesh->GetAttributeByUniqueId(
        static_cast<uint32_t>(e.Get("attributes").Get("POSITION").GetNumberAsInt()));
    if (!attr || attr->num_components() != 3) fail(where + ": Draco stream has no 3-component POSITION attribute");
    const uint32_t np = mesh->num_points();
    if (np > kMaxElements || mesh->num_faces() > kMaxElements) fail(where + ": Draco mesh too large");
    positions->resize(size_t(np) * 3);
    for (uint32_t i = 0; i < np; ++i) {
      float v[3];
      if (!attr->ConvertValue<float>(attr->mapped_index(draco::PointIndex(i)), 3, v)) fail(where + ": Draco POSITION unreadable");
      for (int c = 0; c < 3; ++c) (*positions)[size_t(i) * 3 + c] = v[c];
    }
    const tinygltf::Value& attributes = e.Get("attributes");
    if (attributes.Has("TEXCOORD_0") && attributes.Get("TEXCOORD_0").IsNumber()) {
      const draco::PointAttribute* tex =
          mesh->GetAttributeByUniqueId(static_cast<uint32_t>(attributes.Get("TEXCOORD_0").GetNumberAsInt()));
      if (tex && tex->num_components() == 2) {
        uv->resize(size_t(np) * 2);
        for (uint32_t i = 0; i < np; ++i) {
          float v[2];
          if (!tex->ConvertValue<float>(tex->mapped_index(draco::PointIndex(i)), 2, v)) {
            uv->clear();
            break;
          }
          (*uv)[size_t(i) * 2] = v[0], (*uv)[size_t(i) * 2 + 1] = v[1];
        }
      }
    }
    indices->reserve(size_t(mesh->num_faces()) * 3);
    for (draco::FaceIndex f(0); f < mesh->num_faces(); ++f)
      for (int k = 0; k < 3; ++k) indices->push_back(mesh->face(f)[k].value());
  }

  // A number of a material's JSON, or `fallback` when absent or not a finite number.
  static float number(const json& o, const char* key, float fallback) {
    if (!o.is_object() || !o.contains(key) || !o[key].is_number()) return fallback;
    const double v = o[key].get<double>();
    return std::isfinite(v) ? static_cast<float>(v) : fallback;
  }
  template <size_t N>
  static void numbers(const json& o, const char* key, std::array<float, N>* out) {
    if (!o.is_object() || !o.contains(key) || !o[key].is_array() || o[key].size() != N) return;
    for (size_t i = 0; i < N; ++i)
      if (o[key][i].is_number() && std::isfinite(o[key][i].get<double>())) (*out)[i] = o[key][i].get<float>();
  }
  static int index_of(const json& o, const char* key) {
    if (!o.is_object() || !o.contains(key) || !o[key].is_number_integer()) return -1;
    const int64_t v = o[key].get<int64_t>();
    return v >= 0 && v < (int64_t(1) << 30) ? static_cast<int>(v) : -1;
  }
  static const json& element(const json& array, int i) {
    static const json none;
    return array.is_array() && i >= 0 && static_cast<size_t>(i) < array.size() ? array[static_cast<size_t>(i)] : none;
  }

  // The materials the scene's meshes use, and their base-colour images. A material that
  // does not exist, or an image that cannot be had (a missing file, an unknown format),
  // drops only that material or texture: the mesh still animates.
  void read_materials(Scene& scene) {
    const json& materials = look_["materials"];
    std::map<int, int> material_of, image_of;  // file index -> Scene index
    for (SceneMesh& m : scene.meshes) {
      if (m.material < 0 || !element(materials, m.material).is_object()) {
        m.material = -1;
        continue;
      }
      auto known = material_of.find(m.material);
      if (known != material_of.end()) {
        m.material = known->second;
        continue;
      }
      if (scene.materials.size() >= kMaxMaterials) fail("more than " + std::to_string(kMaxMaterials) + " materials");
      const json& mj = element(materials, m.material);
      SceneMaterial out;
      if (mj.contains("name") && mj["name"].is_string()) out.name = mj["name"].get<std::string>();
      const json& pbr = mj.contains("pbrMetallicRoughness") ? mj["pbrMetallicRoughness"] : json();
      numbers(pbr, "baseColorFactor", &out.base_color);
      out.metallic = number(pbr, "metallicFactor", 1.f);
      out.roughness = number(pbr, "roughnessFactor", 1.f);
      numbers(mj, "emissiveFactor", &out.emissive);
      if (mj.contains("alphaMode") && mj["alphaMode"].is_string()) {
        const std::string mode = mj["alphaMode"].get<std::string>();
        if (mode == "MASK" || mode == "BLEND") out.alpha_mode = mode;
      }
      out.alpha_cutoff = number(mj, "alphaCutoff", 0.5f);
      out.double_sided = mj.contains("doubleSided") && mj["doubleSided"].is_boolean() && mj["doubleSided"].get<bool>();
      if (pbr.is_object() && pbr.contains("baseColorTexture") && index_of(pbr["baseColorTexture"], "texCoord") <= 0) {
        const json& info = pbr["baseColorTexture"];
        const json& texture = element(look_["textures"], index_of(info, "index"));
        int source = index_of(texture, "source");
        if (texture.is_object() && texture.contains("extensions") && texture["extensions"].is_object())
          for (const char* ext : {"KHR_texture_basisu", "EXT_texture_webp"})
            if (texture["extensions"].contains(ext)) source = index_of(texture["extensions"][ext], "source");
        const int image = source < 0 ? -1 : image_of.count(source) ? image_of[source] : read_image(scene, source);
        image_of[source] = image;
        out.image = image;
        const json& sampler = element(look_["samplers"], index_of(texture, "sampler"));
        out.mag_filter = std::max(index_of(sampler, "magFilter"), 0);
        out.min_filter = std::max(index_of(sampler, "minFilter"), 0);
        if (index_of(sampler, "wrapS") > 0) out.wrap_s = index_of(sampler, "wrapS");
        if (index_of(sampler, "wrapT") > 0) out.wrap_t = index_of(sampler, "wrapT");
        if (info.contains("extensions") && info["extensions"].is_object() && info["extensions"].contains("KHR_texture_transform")) {
          const json& tt = info["extensions"]["KHR_texture_transform"];
          out.uv_transform = true;
          numbers(tt, "offset", &out.uv_offset);
          numbers(tt, "scale", &out.uv_scale);
          out.uv_rotation = number(tt, "rotation", 0.f);
        }
      }
      material_of[m.material] = static_cast<int>(scene.materials.size());
      m.material = static_cast<int>(scene.materials.size());
      scene.materials.push_back(std::move(out));
    }
  }

  // Image `source` of the file into scene.images: its index, or -1 when it cannot be had.
  int read_image(Scene& scene, int source) {
    const json& ij = element(look_["images"], source);
    if (!ij.is_object()) return -1;
    std::vector<uint8_t> bytes;
    const int view = index_of(ij, "bufferView");
    if (view >= 0) {
      if (view >= static_cast<int>(model_.bufferViews.size())) return -1;
      bytes = view_bytes(view);
    } else if (ij.contains("uri") && ij["uri"].is_string()) {
      const std::string uri = ij["uri"].get<std::string>();
      if (uri.rfind("data:", 0) == 0) {
        const size_t comma = uri.find(',');
        if (comma == std::string::npos || uri.rfind(";base64", comma) == std::string::npos ||
            (uri.size() - comma) / 4 * 3 > image_bytes_left(scene) || !base64_decode(uri, comma + 1, &bytes))
          return -1;
      } else if (uri.find("://") == std::string::npos && !uri.empty() && uri[0] != '/') {
        bytes = read_beside(name_, uri);
      }
    }
    return keep_image(scene, std::move(bytes));
  }

  std::string name_;
  std::map<std::string, json> look_;  // the file's materials, textures, images and samplers
  std::vector<std::vector<int>> primitive_materials_;  // per mesh, per primitive: its material
  tinygltf::Model model_;
  std::vector<bool> placeholder_;
  std::map<int, std::vector<uint8_t>> views_;
  size_t decoded_bytes_ = 0;
};

}  // namespace

Scene read_gltf_bytes(const uint8_t* data, size_t size, const std::string& name) {
  return guard_reading(name, [&] { return GltfReader(name).read(data, size); });
}

}  // namespace codetalker::io
