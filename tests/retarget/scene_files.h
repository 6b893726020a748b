// Small glTF files written by the tests (and the fuzz seeds): a 3x3 grid, plain, meshopt-
// or Draco-compressed, and a two-node scene with quantized positions and a morph target.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace codetalker::test::scene_files {

constexpr int kGridVertices = 9;
std::vector<float> grid_positions();      // 9*3, z = x*y/4 (a gentle saddle)
std::vector<int32_t> grid_triangles();    // 8 triangles
// The grid as glTF: bufferView 0 = positions (float), 1 = indices (uint16); and its BIN.
nlohmann::json grid_json();
std::vector<uint8_t> grid_bin();
// A GLB container around `json` and `bin`.
std::vector<uint8_t> glb(const nlohmann::json& json, const std::vector<uint8_t>& bin);
// The grid with both bufferViews meshopt-compressed (positions EXPONENTIAL-filtered) and a
// fallback buffer; `corrupt` damages the vertex stream.
std::vector<uint8_t> meshopt_glb(bool corrupt);
// The grid as one KHR_draco_mesh_compression primitive.
std::vector<uint8_t> draco_glb();
// Parent (translate (10,0,0), scale 2) -> child (rotate 90 deg about z) -> mesh "": primitive 0
// a float quad, indexed, with target "smile" (delta (1,0,0) on vertex 0, weight 0.25);
// primitive 1 three normalized SHORT vertices (KHR_mesh_quantization), not indexed.
std::vector<uint8_t> transformed_glb();
// The grid as .gltf with its buffer in a .bin file beside it.
void write_gltf_with_bin(const std::string& path);

}  // namespace codetalker::test::scene_files
