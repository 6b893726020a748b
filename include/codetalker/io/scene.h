// A character as read from a file: its meshes in scene (world) space, each with its
// triangles and morph targets. One type every command takes; no command parses a file
// format itself.
//   - glTF 2.0 (.gltf + buffers, .glb) through tinygltf, with EXT_meshopt_compression
//     (meshoptimizer), KHR_mesh_quantization and KHR_draco_mesh_compression (Draco) decoded
//     here; textures and materials are skipped.
//   - PLY and OBJ through io::read_mesh (vertices as stored, one mesh).
//   - FBX, DAE and the other formats Assimp reads, through Assimp.
// Every node transform is applied (positions: the whole affine map; morph deltas: its
// linear part). Malformed input raises FormatError naming the file; every element count
// is checked against the bytes that hold it before anything is allocated.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/mesh.h"

namespace codetalker::io {

struct MorphTarget {
  std::string name;            // extras.targetNames / Assimp's anim-mesh name / "target_<i>"
  std::vector<float> deltas;   // V*3 position offsets, world space
  float default_weight = 0.f;  // the mesh's `weights` (a default pose, not the neutral face)
};

struct SceneMesh {
  std::string name;                 // the mesh's name, else its node's, else "mesh_<i>"
  int node = -1;                    // index of the node that instances it (-1: none, PLY/OBJ)
  int mesh = -1;                    // index of the mesh in the file
  std::array<double, 16> world{};   // the node's world matrix, column-major (identity for PLY/OBJ)
  std::vector<float> positions;     // V*3, world space (the base mesh: every weight 0)
  std::vector<int32_t> triangles;   // F*3, 0-based
  std::vector<MorphTarget> targets;
  int64_t num_vertices() const { return static_cast<int64_t>(positions.size() / 3); }
  int64_t num_triangles() const { return static_cast<int64_t>(triangles.size() / 3); }
  Mesh as_mesh() const { return Mesh{positions, triangles}; }
};

struct Scene {
  std::string path;
  std::vector<SceneMesh> meshes;  // one per node instancing a mesh (all primitives joined)
};

// Dispatches on the extension (any case): .gltf/.glb, .ply/.obj, else Assimp.
Scene read_scene(const std::string& path);
// glTF bytes (a .glb, or the JSON of a .gltf whose buffers are data URIs or files beside
// `name`); `name` is used in error messages and to resolve external buffers.
Scene read_gltf_bytes(const uint8_t* data, size_t size, const std::string& name);

// The mesh `spec` names: an exact mesh name, else an index; "" = the mesh with the most
// morph targets, else the one with the most vertices. Throws FormatError naming the file
// and the meshes it has when nothing matches.
size_t pick_scene_mesh(const Scene& scene, const std::string& spec);

// One line per mesh: "0 head: 2694 vertices, 5032 triangles, 52 morph targets".
std::string describe_scene(const Scene& scene);

}  // namespace codetalker::io
