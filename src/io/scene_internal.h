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

// The formats read through Assimp (lower-case extensions: fbx, dae, 3ds, stl).
const std::vector<std::string>& assimp_extensions();

}  // namespace codetalker::io
