#include "scene_files.h"

#include <draco/compression/encode.h>
#include <draco/mesh/triangle_soup_mesh_builder.h>
#include <meshoptimizer.h>

#include <cstring>
#include <fstream>

namespace codetalker::test::scene_files {

using nlohmann::json;

namespace {

void append(std::vector<uint8_t>& out, const void* p, size_t n) {
  const auto* b = static_cast<const uint8_t*>(p);
  out.insert(out.end(), b, b + n);
  while (out.size() % 4) out.push_back(0);
}
void put32(std::vector<uint8_t>& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
}
std::vector<uint16_t> grid_indices16() {
  std::vector<uint16_t> out;
  for (int32_t i : grid_triangles()) out.push_back(static_cast<uint16_t>(i));
  return out;
}
json grid_scene(json mesh) {
  return {{"asset", {{"version", "2.0"}}}, {"scene", 0}, {"scenes", {{{"nodes", {0}}}}},
          {"nodes", {{{"mesh", 0}, {"name", "grid"}}}}, {"meshes", {mesh}}};
}

}  // namespace

std::vector<float> grid_positions() {
  std::vector<float> p;
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 3; ++x) p.insert(p.end(), {float(x), float(y), float(x * y) / 4});
  return p;
}

std::vector<int32_t> grid_triangles() {
  std::vector<int32_t> t;
  for (int y = 0; y < 2; ++y)
    for (int x = 0; x < 2; ++x) {
      const int a = y * 3 + x;
      t.insert(t.end(), {a, a + 1, a + 4, a, a + 4, a + 3});
    }
  return t;
}

json grid_json() {
  json j = grid_scene({{"primitives", {{{"attributes", {{"POSITION", 0}}}, {"indices", 1}}}}});
  j["buffers"] = {{{"byteLength", grid_bin().size()}}};
  j["bufferViews"] = {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 108}},
                      {{"buffer", 0}, {"byteOffset", 108}, {"byteLength", 48}}};
  j["accessors"] = {{{"bufferView", 0}, {"componentType", 5126}, {"count", 9}, {"type", "VEC3"}},
                    {{"bufferView", 1}, {"componentType", 5123}, {"count", 24}, {"type", "SCALAR"}}};
  return j;
}

std::vector<uint8_t> grid_bin() {
  std::vector<uint8_t> bin;
  const auto p = grid_positions();
  const auto i = grid_indices16();
  append(bin, p.data(), p.size() * 4);
  append(bin, i.data(), i.size() * 2);
  return bin;
}

std::vector<uint8_t> glb(const json& j, const std::vector<uint8_t>& bin) {
  std::string text = j.dump();
  while (text.size() % 4) text.push_back(' ');
  std::vector<uint8_t> out;
  put32(out, 0x46546C67), put32(out, 2), put32(out, static_cast<uint32_t>(12 + 8 + text.size() + 8 + bin.size()));
  put32(out, static_cast<uint32_t>(text.size())), put32(out, 0x4E4F534A);
  out.insert(out.end(), text.begin(), text.end());
  put32(out, static_cast<uint32_t>(bin.size())), put32(out, 0x004E4942);
  out.insert(out.end(), bin.begin(), bin.end());
  return out;
}

std::vector<uint8_t> meshopt_glb(bool corrupt) {
  const auto p = grid_positions();
  std::vector<uint8_t> filtered(p.size() * 4);
  meshopt_encodeFilterExp(filtered.data(), kGridVertices, 12, 24, p.data());
  std::vector<uint8_t> vbuf(meshopt_encodeVertexBufferBound(kGridVertices, 12));
  vbuf.resize(meshopt_encodeVertexBuffer(vbuf.data(), vbuf.size(), filtered.data(), kGridVertices, 12));
  std::vector<unsigned> idx;
  for (int32_t i : grid_triangles()) idx.push_back(static_cast<unsigned>(i));
  std::vector<uint8_t> ibuf(meshopt_encodeIndexBufferBound(idx.size(), kGridVertices));
  ibuf.resize(meshopt_encodeIndexBuffer(ibuf.data(), ibuf.size(), idx.data(), idx.size()));
  if (corrupt)
    for (size_t k = 1; k < vbuf.size(); ++k) vbuf[k] = 0xff;
  std::vector<uint8_t> bin;
  append(bin, vbuf.data(), vbuf.size());
  const size_t ioff = bin.size();
  append(bin, ibuf.data(), ibuf.size());
  json j = grid_json();
  j["extensionsUsed"] = {"EXT_meshopt_compression"};
  j["extensionsRequired"] = {"EXT_meshopt_compression"};
  j["buffers"] = {{{"byteLength", bin.size()}},
                  {{"byteLength", 156}, {"extensions", {{"EXT_meshopt_compression", {{"fallback", true}}}}}}};
  j["bufferViews"] = {
      {{"buffer", 1}, {"byteOffset", 0}, {"byteLength", 108}, {"byteStride", 12},
       {"extensions", {{"EXT_meshopt_compression", {{"buffer", 0}, {"byteOffset", 0}, {"byteLength", vbuf.size()},
                                                    {"byteStride", 12}, {"count", kGridVertices}, {"mode", "ATTRIBUTES"},
                                                    {"filter", "EXPONENTIAL"}}}}}},
      {{"buffer", 1}, {"byteOffset", 108}, {"byteLength", 48},
       {"extensions", {{"EXT_meshopt_compression", {{"buffer", 0}, {"byteOffset", ioff}, {"byteLength", ibuf.size()},
                                                    {"byteStride", 2}, {"count", 24}, {"mode", "TRIANGLES"}}}}}}};
  return glb(j, bin);
}

std::vector<uint8_t> draco_glb() {
  const auto p = grid_positions();
  const auto t = grid_triangles();
  draco::TriangleSoupMeshBuilder b;
  b.Start(static_cast<int>(t.size() / 3));
  const int att = b.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  for (size_t f = 0; f < t.size() / 3; ++f)
    b.SetAttributeValuesForFace(att, draco::FaceIndex(static_cast<uint32_t>(f)), &p[3 * static_cast<size_t>(t[3 * f])],
                                &p[3 * static_cast<size_t>(t[3 * f + 1])], &p[3 * static_cast<size_t>(t[3 * f + 2])]);
  std::unique_ptr<draco::Mesh> mesh = b.Finalize();
  draco::Encoder enc;
  enc.SetAttributeQuantization(draco::GeometryAttribute::POSITION, 14);
  draco::EncoderBuffer buf;
  if (!enc.EncodeMeshToBuffer(*mesh, &buf).ok()) return {};
  std::vector<uint8_t> bin;
  append(bin, buf.data(), buf.size());
  json j = grid_scene({{"primitives",
                        {{{"attributes", {{"POSITION", 0}}},
                          {"indices", 1},
                          {"extensions", {{"KHR_draco_mesh_compression",
                                           {{"bufferView", 0}, {"attributes", {{"POSITION", mesh->attribute(att)->unique_id()}}}}}}}}}}});
  j["extensionsUsed"] = {"KHR_draco_mesh_compression"};
  j["buffers"] = {{{"byteLength", bin.size()}}};
  j["bufferViews"] = {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", buf.size()}}};
  j["accessors"] = {{{"componentType", 5126}, {"count", mesh->num_points()}, {"type", "VEC3"}},
                    {{"componentType", 5123}, {"count", t.size()}, {"type", "SCALAR"}}};
  return glb(j, bin);
}

std::vector<uint8_t> transformed_glb() {
  std::vector<uint8_t> bin;
  const float quad[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  const uint16_t idx[6] = {0, 1, 2, 0, 2, 3};
  const float delta[12] = {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
  const int16_t tri[12] = {0, 0, 32767, 0, 32767, 0, 32767, 0, 0, 16384, 32767, 0};  // xyz + pad per vertex
  const float zeros[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  append(bin, quad, sizeof quad);    // 0: 48
  append(bin, idx, sizeof idx);      // 48: 12
  append(bin, delta, sizeof delta);  // 60: 48
  append(bin, tri, sizeof tri);      // 108: 24
  append(bin, zeros, sizeof zeros);  // 132: 36
  json j = {{"asset", {{"version", "2.0"}}},
            {"extensionsUsed", {"KHR_mesh_quantization"}},
            {"scene", 0},
            {"scenes", {{{"nodes", {0}}}}},
            {"nodes", {{{"name", "parent"}, {"translation", {10, 0, 0}}, {"scale", {2, 2, 2}}, {"children", {1}}},
                       {{"name", "child"}, {"rotation", {0, 0, 0.70710678118, 0.70710678118}}, {"mesh", 0}}}},
            {"meshes", {{{"weights", {0.25}},
                         {"extras", {{"targetNames", {"smile"}}}},
                         {"primitives", {{{"attributes", {{"POSITION", 0}}}, {"indices", 1}, {"targets", {{{"POSITION", 2}}}}},
                                         {{"attributes", {{"POSITION", 3}}}, {"targets", {{{"POSITION", 4}}}}}}}}}},
            {"buffers", {{{"byteLength", bin.size()}}}},
            {"bufferViews", {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 48}},
                             {{"buffer", 0}, {"byteOffset", 48}, {"byteLength", 12}},
                             {{"buffer", 0}, {"byteOffset", 60}, {"byteLength", 48}},
                             {{"buffer", 0}, {"byteOffset", 108}, {"byteLength", 24}, {"byteStride", 8}},
                             {{"buffer", 0}, {"byteOffset", 132}, {"byteLength", 36}}}},
            {"accessors", {{{"bufferView", 0}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"}},
                           {{"bufferView", 1}, {"componentType", 5123}, {"count", 6}, {"type", "SCALAR"}},
                           {{"bufferView", 2}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"}},
                           {{"bufferView", 3}, {"componentType", 5122}, {"normalized", true}, {"count", 3}, {"type", "VEC3"}},
                           {{"bufferView", 4}, {"componentType", 5126}, {"count", 3}, {"type", "VEC3"}}}}};
  return glb(j, bin);
}

void write_gltf_with_bin(const std::string& path) {
  const std::string bin_name = "grid.bin";
  const std::string dir = path.substr(0, path.rfind('/') + 1);
  const auto bin = grid_bin();
  std::ofstream(dir + bin_name, std::ios::binary).write(reinterpret_cast<const char*>(bin.data()), static_cast<std::streamsize>(bin.size()));
  json j = grid_json();
  j["buffers"][0]["uri"] = bin_name;
  std::ofstream(path) << j.dump();
}

}  // namespace codetalker::test::scene_files
