// glTF 2.0 binary (.glb) of a whole character scene: several meshes (head, eyes, teeth...),
// each still or animated by morph targets, one animation clip driving every animated mesh's
// `weights` at the clip's frame rate. What `retarget apply --out X.glb` (the target scene,
// its head retargeted and the other meshes moved with it) and `rig solve --out W.glb` (the
// rig scene with its own morph targets and the solved weights) write. The single-mesh
// export of include/codetalker/export/gltf.h is this writer with one mesh.
//
// Layout (docs/EXPORT.md, "Scenes"): one node per mesh, in the order given, with no
// transform (positions are given in scene space); POSITION the mesh's base, NORMAL its smooth
// normals, TEXCOORD_0 when given, indices uint16 when they fit; a mesh's material is the
// scene's material it names (the character's own, with its base-colour image embedded and
// KHR_texture_transform / KHR_texture_basisu declared when used), else its colour;
// one animation "speech" with one channel per animated mesh (sampler input = t / fps, shared).
// A mesh moves in one of two ways:
//   - `frames` (absolute positions per frame): morph targets by PCA or one per frame, as
//     gltf.h (the tolerance relative to the size of mesh `primary`); a mesh other than the
//     primary whose frames never leave its base by more than that tolerance is written still;
//   - `targets` (K deltas, with names) and `weights` (num_frames × K): written as given;
//     without `weights` the targets are kept with `default_weights` and no channel.
// No LibTorch types here. Thread safety: every function may run on any number of threads.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/export/gltf.h"
#include "codetalker/io/scene.h"

namespace codetalker::exporter {

struct SceneMeshInput {
  std::string name;             // node, mesh and material name
  std::vector<float> base;      // V*3, scene space
  std::vector<int32_t> faces;   // F*3
  // Motion by frames: num_frames × V*3 floats, absolute, row-major. Not owned; or, when
  // `frames` is null, `frame_data` (owned) when not empty.
  const float* frames = nullptr;
  std::vector<float> frame_data;
  const float* motion_frames() const { return frames ? frames : frame_data.empty() ? nullptr : frame_data.data(); }
  // Motion by given morph targets: K × V*3 deltas, their names (K), and num_frames × K
  // weights (empty: no animation channel; the mesh's weights are default_weights, else 0).
  std::vector<std::vector<float>> targets;
  std::vector<std::string> target_names;
  std::vector<float> weights;
  std::vector<float> default_weights;
  float color[4] = {0.7f, 0.7f, 0.7f, 1.0f};  // base colour (linear RGBA) when material < 0
  int material = -1;            // SceneGlbInput::materials index (-1: a material of `color`)
  std::vector<float> texcoords;  // V*2 TEXCOORD_0 (empty: none)
  std::string source;  // where it came from, for error messages ("" = name)
};

struct SceneGlbInput {
  std::vector<SceneMeshInput> meshes;
  std::vector<io::SceneMaterial> materials;  // the character's own (as read), by index
  std::vector<io::SceneImage> images;        // their images
  int64_t num_frames = 0;
  double fps = 30.0;
  size_t primary = 0;  // the mesh whose size the tolerance and extras.face_size refer to (the head)
  int64_t basis = -1;  // for `frames` meshes, as GlbInput::basis
  double tolerance = 1e-4;
  Interpolation interpolation = Interpolation::Linear;
  std::string audio_uri;  // extras.audio when not empty
  std::string frames_name = "animation";  // error messages
};

struct SceneGlbStats {
  struct Mesh {
    std::string name;
    int64_t vertices = 0, triangles = 0, targets = 0;
    bool animated = false;  // has a weights channel
    double max_error = 0;   // `frames` meshes: max vertex error of the morph reconstruction
  };
  std::vector<Mesh> meshes;
  int64_t frames = 0;
  double face_size = 0;   // bounding-box diagonal of the primary mesh
  double max_error = 0;   // the largest of the meshes'
  bool one_per_frame = false;
  uint64_t bytes = 0;
  double seconds = 0;
};

// The .glb in memory. Throws codetalker::Error / FormatError naming the mesh's source or
// frames_name on bad input: no meshes or frames, sizes that disagree, NaN or infinite values,
// no faces, face indices out of range, fps not positive, a primary out of range.
std::string scene_glb_bytes(const SceneGlbInput& in, SceneGlbStats* stats = nullptr);

// Atomic file; `audio_path` copied beside it as write_glb does (nothing written on bad input).
SceneGlbStats write_scene_glb(const SceneGlbInput& in, const std::string& out_path, const std::string& audio_path = "");

// "wrote X.glb: 4 meshes (2 animated), 120 frames, 4368 vertices, 37 morph targets, max vertex
// error ..., 1.2 MB in 0.3 s" and one line per mesh.
std::string describe(const SceneGlbStats& s, const std::string& out_path);

}  // namespace codetalker::exporter
