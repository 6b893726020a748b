// Shared by the scene readers (src/io/scene*.cpp).
#pragma once

#include <string>
#include <cstdint>
#include <vector>

#include "codetalker/io/scene.h"

namespace codetalker::io {

// Moves a mesh read in its node's space into world space: positions by the whole of
// `mesh.world`, morph deltas by its linear part.
void transform_scene_mesh(SceneMesh& mesh);

// The image format by its first bytes: "image/png", "image/jpeg", "image/ktx2", "image/webp",
// or "" for anything else (which no material takes).
std::string image_mime(const std::vector<uint8_t>& bytes);

// Materials' images, for both readers: one image file beside a scene at most
// kMaxImageBytes, all the images kept of one scene at most kMaxSceneImageBytes.
constexpr uint64_t kMaxImageBytes = uint64_t(1) << 28;
constexpr uint64_t kMaxSceneImageBytes = uint64_t(1) << 29;
// What `scene` may still keep of images.
uint64_t image_bytes_left(const Scene& scene);
// `file` (a relative path) in the directory of `scene_path`, at most kMaxImageBytes; empty
// when it cannot be read.
std::vector<uint8_t> read_beside(const std::string& scene_path, const std::string& file);
// `bytes` kept as an image of `scene` when it is a format glTF takes and fits what is left:
// its index in scene.images, else -1.
int keep_image(Scene& scene, std::vector<uint8_t> bytes);

// The formats read through Assimp (lower-case extensions: fbx, dae, 3ds, stl).
const std::vector<std::string>& assimp_extensions();

}  // namespace codetalker::io
