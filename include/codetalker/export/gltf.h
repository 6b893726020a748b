// glTF 2.0 binary (.glb) export of a vertex animation: one mesh (the rest face, with
// per-vertex normals), the animation as morph targets, one animation channel driving the
// node's morph `weights` at the clip's frame rate. What `codetalker export`,
// `predict --glb` and `demo` write, and what a server can send from memory.
//
// Layout of the file (docs/EXPORT.md):
//   - the mesh's POSITION is the rest face `base` (the template), NORMAL its smooth vertex
//     normals (render::vertex_normals), indices the triangles (uint16 when they fit);
//   - morph targets hold POSITION displacements from `base`. Either a PCA basis
//     (`basis` > 0 targets, or the fewest that reconstruct every frame within `tolerance` ×
//     the face size) with per-frame weights in [-1, 1], or one target per frame (`basis` 0)
//     whose weights are one-hot (frame t = base + target t, exact up to float rounding);
//   - one animation, sampler input = frame times t / fps, output = the weights, LINEAR or
//     STEP interpolation;
//   - `extras` (root and scene, which three.js exposes as scene.userData):
//     {"fps", "frames", "audio" (when given), "morph": "pca"|"frames", "max_error", "face_size"}.
//
// No LibTorch types here: float arrays and shapes. The PCA runs with LibTorch: a blocked
// randomized range finder with fixed test vectors, then the exact PCA inside its span
// (deterministic for the same input and thread count; docs/EXPORT.md).
// Thread safety: every function may run on any number of threads at once.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::exporter {

enum class Interpolation { Linear, Step };
Interpolation parse_interpolation(const std::string& name);  // "linear" | "step"; else Error
const char* interpolation_name(Interpolation i);

struct GlbInput {
  // The rest face: V*3 floats (x y z ...), and F*3 triangle indices into it.
  std::vector<float> base;
  std::vector<int32_t> faces;
  // The animation: num_frames × V*3 floats, row-major, template included (absolute
  // positions, as `predict` writes them). Not owned.
  const float* frames = nullptr;
  int64_t num_frames = 0;
  int64_t frame_floats = 0;  // floats per frame as the source says (e.g. an npy's V*3); 0 = base.size()
  double fps = 30.0;
  // -1: the fewest PCA targets with max vertex error <= tolerance × face size;
  //  0: one target per frame; K > 0: K PCA targets (at most num_frames).
  int64_t basis = -1;
  double tolerance = 1e-4;  // relative to the face size: the bounding-box diagonal of `base`
  Interpolation interpolation = Interpolation::Linear;
  std::string audio_uri;  // written to extras.audio when not empty (a file name beside the .glb)
  // Names used in error messages (the files the arrays came from).
  std::string frames_name = "animation", mesh_name = "mesh";
};

struct GlbStats {
  int64_t frames = 0, vertices = 0, triangles = 0;
  int64_t targets = 0;         // morph targets written
  bool one_per_frame = false;  // basis 0
  double face_size = 0;        // bounding-box diagonal of the base mesh
  double max_error = 0;        // max over frames and vertices of |reconstruction - input| (model units),
                               // reconstructed from the float32 data in the file
  double max_error_relative() const { return face_size > 0 ? max_error / face_size : 0; }
  uint64_t bytes = 0;          // size of the .glb
  double seconds = 0;          // wall time of building it
};

// Builds the .glb in memory. Throws codetalker::Error / FormatError naming frames_name or
// mesh_name on bad input: no frames, frame size not base size, NaN or infinite values, no
// faces, face indices out of range, fps not positive, basis < -1.
std::string glb_bytes(const GlbInput& in, GlbStats* stats = nullptr);

// Writes glb_bytes(in) to `out_path` atomically (temp + rename). When `audio_path` is not
// empty, the audio file is copied beside it with the .glb's stem and the source's
// extension (ANIM.glb + speech.wav → ANIM.wav, also atomic) and referenced in extras.audio
// (`in.audio_uri` is ignored then). Nothing is written when the input is bad.
GlbStats write_glb(const GlbInput& in, const std::string& out_path, const std::string& audio_path = "");

// Where write_glb copies `audio_path` for `out_path`.
std::string audio_path_beside(const std::string& out_path, const std::string& audio_path);

// One line for a CLI: "wrote ANIM.glb: 120 frames, 5023 vertices, 14 PCA targets,
// max vertex error 2.1e-06 (1.3e-05 of the face size 0.162), 1.2 MB in 0.08 s".
std::string describe(const GlbStats& s, const std::string& out_path);

}  // namespace codetalker::exporter
