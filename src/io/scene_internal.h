// Shared by the scene readers (src/io/scene*.cpp).
#pragma once

#include <string>

#include "codetalker/io/scene.h"

namespace codetalker::io {

// Moves a mesh read in its node's space into world space: positions by the whole of
// `mesh.world`, morph deltas by its linear part.
void transform_scene_mesh(SceneMesh& mesh);

// FBX, DAE and whatever else Assimp reads (src/io/scene_assimp.cpp).
Scene read_assimp_scene(const std::string& path);

}  // namespace codetalker::io
