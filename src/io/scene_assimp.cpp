// Meshes made in DCC tools (FBX, DAE, 3DS, ...) through Assimp: every node instancing
// meshes becomes one SceneMesh (its meshes joined), morph targets from aiAnimMesh.
#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/io/reading.h"
#include "scene_internal.h"

namespace codetalker::io {

namespace {

void visit(const aiScene* s, const aiNode* node, const aiMatrix4x4& parent, int depth, Scene& scene, int* counter) {
  if (depth > 256) throw FormatError(scene.path, "node hierarchy deeper than 256 levels");
  const aiMatrix4x4 world = parent * node->mTransformation;
  const int index = (*counter)++;
  if (node->mNumMeshes > 0) {
    SceneMesh m;
    m.node = index;
    m.mesh = static_cast<int>(node->mMeshes[0]);
    m.name = node->mName.length ? node->mName.C_Str() : "";
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) m.world[c * 4 + r] = world[r][c];
    for (unsigned k = 0; k < node->mNumMeshes; ++k) {
      if (node->mMeshes[k] >= s->mNumMeshes) throw FormatError(scene.path, "node refers to a mesh that does not exist");
      const aiMesh* mesh = s->mMeshes[node->mMeshes[k]];
      if (!(mesh->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
      if (m.name.empty() && mesh->mName.length) m.name = mesh->mName.C_Str();
      const int32_t base = static_cast<int32_t>(m.num_vertices());
      if (k > 0 && mesh->mNumAnimMeshes != m.targets.size())
        throw FormatError(scene.path, "node " + m.name + ": its meshes have different numbers of morph targets");
      if (m.targets.empty()) m.targets.resize(mesh->mNumAnimMeshes);
      for (unsigned i = 0; i < mesh->mNumVertices; ++i)
        for (int c = 0; c < 3; ++c) {
          const float v = mesh->mVertices[i][static_cast<unsigned>(c)];
          if (!std::isfinite(v)) throw FormatError(scene.path, "a vertex coordinate is not finite (NaN or infinity)");
          m.positions.push_back(v);
        }
      for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
        const aiFace& face = mesh->mFaces[f];
        if (face.mNumIndices != 3) continue;
        for (int c = 0; c < 3; ++c) {
          if (face.mIndices[c] >= mesh->mNumVertices) throw FormatError(scene.path, "a face index is out of range");
          m.triangles.push_back(base + static_cast<int32_t>(face.mIndices[c]));
        }
      }
      for (unsigned t = 0; t < mesh->mNumAnimMeshes; ++t) {
        const aiAnimMesh* am = mesh->mAnimMeshes[t];
        auto& target = m.targets[t];
        if (target.name.empty()) target.name = am->mName.length ? am->mName.C_Str() : "target_" + std::to_string(t);
        target.default_weight = std::isfinite(am->mWeight) ? am->mWeight : 0.f;
        target.deltas.resize(static_cast<size_t>(base) * 3, 0.f);
        for (unsigned i = 0; i < mesh->mNumVertices; ++i)
          for (int c = 0; c < 3; ++c) {
            const float d = am->mVertices && am->mNumVertices == mesh->mNumVertices
                                ? am->mVertices[i][static_cast<unsigned>(c)] - mesh->mVertices[i][static_cast<unsigned>(c)]
                                : 0.f;
            target.deltas.push_back(std::isfinite(d) ? d : 0.f);
          }
      }
    }
    for (auto& t : m.targets) t.deltas.resize(m.positions.size(), 0.f);
    if (!m.triangles.empty()) {
      if (m.name.empty()) m.name = "mesh_" + std::to_string(m.mesh);
      transform_scene_mesh(m);
      scene.meshes.push_back(std::move(m));
    }
  }
  for (unsigned c = 0; c < node->mNumChildren; ++c) visit(s, node->mChildren[c], world, depth + 1, scene, counter);
}

}  // namespace

Scene read_assimp_scene(const std::string& path) {
  return guard_reading(path, [&] {
    Assimp::Importer importer;
    importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE, aiPrimitiveType_POINT | aiPrimitiveType_LINE);
    const aiScene* s = importer.ReadFile(path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                                   aiProcess_SortByPType | aiProcess_ValidateDataStructure);
    if (!s || !s->mRootNode) throw FormatError(path, std::string("Assimp cannot read it: ") + importer.GetErrorString());
    Scene scene;
    scene.path = path;
    int counter = 0;
    visit(s, s->mRootNode, aiMatrix4x4(), 0, scene, &counter);
    if (scene.meshes.empty()) throw FormatError(path, "no node of the scene has a mesh with triangles");
    return scene;
  });
}

}  // namespace codetalker::io
