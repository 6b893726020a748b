// A character as read from a file: its meshes in scene (world) space, each with its
// triangles and morph targets. One type every command takes; no command parses a file
// format itself.
//   - glTF 2.0 (.gltf + buffers, .glb) through tinygltf, with EXT_meshopt_compression
//     (meshoptimizer), KHR_mesh_quantization and KHR_draco_mesh_compression (Draco) decoded
//     here; materials (their factors and base-colour texture), the images those use
//     (embedded, or files beside the .gltf) and TEXCOORD_0 are kept, to be written back.
//   - PLY and OBJ through io::read_mesh (vertices as stored, one mesh).
//   - FBX, DAE, 3DS and STL through Assimp, run in a child process so that its crashes on
//     malformed files are errors (other extensions are refused).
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

// An image a material uses, as stored (PNG, JPEG, KTX2, WebP: not decoded).
struct SceneImage {
  std::string mime_type;       // "image/png", "image/jpeg", "image/ktx2", "image/webp"
  std::vector<uint8_t> bytes;
};

// A glTF metallic-roughness material, reduced to what a character's look needs.
struct SceneMaterial {
  std::string name;
  std::array<float, 4> base_color{1, 1, 1, 1};  // baseColorFactor (linear RGBA)
  float metallic = 1, roughness = 1;
  std::array<float, 3> emissive{0, 0, 0};
  std::string alpha_mode = "OPAQUE";  // OPAQUE, MASK or BLEND
  float alpha_cutoff = 0.5f;
  bool double_sided = false;
  int image = -1;  // Scene::images index of the base-colour texture (-1: none)
  // The texture's sampler (glTF enums; 0: not given) and KHR_texture_transform (quantized
  // texture coordinates rely on it: gltfpack stores integers and scales them here).
  int mag_filter = 0, min_filter = 0, wrap_s = 10497, wrap_t = 10497;
  bool uv_transform = false;
  std::array<float, 2> uv_offset{0, 0}, uv_scale{1, 1};
  float uv_rotation = 0;
};

struct SceneMesh {
  std::string name;                 // the mesh's name, else its node's, else "mesh_<i>"
  int node = -1;                    // index of the node that instances it (-1: none, PLY/OBJ)
  int mesh = -1;                    // index of the mesh in the file
  std::array<double, 16> world{};   // the node's world matrix, column-major (identity for PLY/OBJ)
  std::vector<float> positions;     // V*3, world space (the base mesh: every weight 0)
  std::vector<int32_t> triangles;   // F*3, 0-based
  std::vector<MorphTarget> targets;
  std::vector<float> texcoords;     // V*2 TEXCOORD_0 as stored (empty: a primitive has none)
  int material = -1;                // Scene::materials index of its first primitive (-1: none)
  int64_t num_vertices() const { return static_cast<int64_t>(positions.size() / 3); }
  int64_t num_triangles() const { return static_cast<int64_t>(triangles.size() / 3); }
  Mesh as_mesh() const { return Mesh{positions, triangles}; }
};

struct Scene {
  std::string path;
  std::vector<SceneMesh> meshes;  // one per node instancing a mesh (all primitives joined)
  std::vector<SceneMaterial> materials;  // glTF and Assimp formats; empty for PLY and OBJ
  std::vector<SceneImage> images;
};

// Dispatches on the extension (any case): .gltf/.glb, .ply/.obj, .fbx/.dae/.3ds/.stl;
// another extension is refused naming the formats read. Files are read whole, at most 2 GiB.
Scene read_scene(const std::string& path);
// FBX, DAE, 3DS or STL bytes (`extension` lower-case, without the dot) through Assimp, in a
// child process given `seconds` (then killed: a FormatError).
Scene read_assimp_bytes(const uint8_t* data, size_t size, const std::string& extension, const std::string& name,
                        double seconds = 300);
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
