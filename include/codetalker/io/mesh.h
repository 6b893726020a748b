// Triangle meshes: PLY (ascii / binary, either endian) and Wavefront OBJ.
// Readers keep only vertex positions and faces (polygons are fan-triangulated),
// skip everything else, and bound every count by the file size before
// allocating. Malformed input raises FormatError naming the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::io {

struct Mesh {
  std::vector<float> vertices;  // V*3: x0 y0 z0 x1 y1 z1 ...
  std::vector<int32_t> faces;   // F*3 vertex indices (0-based), triangles only
  int64_t num_vertices() const { return static_cast<int64_t>(vertices.size() / 3); }
  int64_t num_faces() const { return static_cast<int64_t>(faces.size() / 3); }
};

// The neighbours of every vertex (vertices sharing an edge of a triangle), sorted,
// without duplicates; an index outside [0, num_vertices) is an Error.
std::vector<std::vector<int32_t>> vertex_neighbours(const std::vector<int32_t>& faces, int64_t num_vertices);

// PLY: vertex x/y/z (any numeric type) and face vertex_indices/vertex_index lists.
Mesh read_ply(const std::string& path);
// Same, from bytes in memory; `name` is used in error messages (and for fuzzing).
Mesh read_ply_bytes(const uint8_t* data, size_t size, const std::string& name);

// OBJ: `v` and `f` lines (f a, a/b, a//c, a/b/c; negative indices are relative).
Mesh read_obj(const std::string& path);
Mesh read_obj_bytes(const uint8_t* data, size_t size, const std::string& name);

// Dispatches on the extension (.ply or .obj, any case).
Mesh read_mesh(const std::string& path);

// Atomic writers. PLY binary is little-endian (float x,y,z; uchar/int lists).
// They refuse meshes whose arrays are not multiples of 3 or whose indices are
// out of range.
void write_ply(const std::string& path, const Mesh& mesh, bool binary = true);
void write_obj(const std::string& path, const Mesh& mesh);
// Writes an OBJ from a raw V*3 vertex buffer (e.g. one frame of an animation).
void write_obj_vertices(const std::string& path, const float* vertices, int64_t num_vertices,
                        const std::vector<int32_t>& faces);

}  // namespace codetalker::io
