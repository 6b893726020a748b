// A blendshape rig driven by vertex animation: per frame, the weights in [0, 1] of the
// rig's morph targets whose pose reproduces the frame (docs/RIG.md).
//
// The pose of weights w is base + sum_k w_k * delta_k (glTF's morph rule: every weight 0 is
// the base mesh; a file's default weights are a pose, not the base). Per frame the solve is a
// bounded least-squares problem on the K x K normal equations, built once per rig:
//
//   min over w in [0,1]^K   |D w - (x - base)|^2 + S sum_k g_k (w_k - w_prev,k)^2 + 2 L sum_k g_k w_k
//
// where g_k = |delta_k|^2 (so the smoothness S and the sparsity L are in weight units for every
// target, whatever its size: L ~ the weight below which a target is dropped) and w_prev is the
// previous frame's solution (also the warm start). Projected Newton with the binding set of
// the box; targets whose deltas are all zero are left at 0 and listed as inactive.
//
// Thread safety: a Rig's solve() is const and may run on any number of threads; the
// streaming solve (solve_next) keeps one stream's state and is not.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/io/scene.h"

namespace codetalker::rig {

// What a rig is made of: the base mesh and its morph targets (world space).
struct Blendshapes {
  std::vector<float> base;                 // V*3
  std::vector<std::vector<float>> deltas;  // K x V*3, position offsets at weight 1
  std::vector<std::string> names;          // K
  std::vector<int32_t> triangles;          // F*3 (for rendering; may be empty)
  std::string source;                      // the file it came from (error messages)
  std::string mesh;                        // the mesh's name in that file
};

// The blendshapes of mesh `mesh` of the scene file `path` (glTF/FBX/...; "" = the mesh with the
// most morph targets, as io::pick_scene_mesh). Throws FormatError naming the file when it
// cannot be read or the mesh has no morph targets.
Blendshapes load_blendshapes(const std::string& path, const std::string& mesh = "");
// The same from a scene already read: mesh `mesh` of it (FormatError naming scene.path when
// that mesh has no morph targets).
Blendshapes blendshapes_of(const io::Scene& scene, size_t mesh);

struct SolveOptions {
  double smooth = 0.01;     // S: weight on (w_t - w_{t-1})^2 relative to each target's size
  double sparsity = 0.0005; // L: an L1 pull towards 0, in weight units
  int max_iterations = 100; // projected Newton steps per frame
  double tolerance = 1e-7;  // stop when no weight moves more than this (projected Newton step)
};

struct SolveReport {
  int64_t frames = 0, targets = 0;
  double residual_percent = 0;     // 100 |solved - frames| / |frames - base| over the whole clip
  double max_vertex_error = 0;     // largest vertex distance, solved vs frames (scene units)
  double motion_rms = 0;           // RMS per-vertex displacement of the frames from the base
  double at_zero_percent = 0;      // weights (active targets, all frames) at 0
  double at_one_percent = 0;       // ... at 1
  double mean_iterations = 0;      // projected Newton steps per frame
  double seconds = 0;              // wall time of the solve
  std::vector<std::string> inactive;  // targets whose deltas are all zero (weights left at 0)
};

struct Solution {
  std::vector<std::string> names;  // K, the rig's own names
  int64_t num_frames = 0;
  std::vector<float> weights;      // num_frames x K, row-major
  SolveReport report;
  const float* frame(int64_t t) const { return weights.data() + t * static_cast<int64_t>(names.size()); }
};

class Rig {
 public:
  // Precomputes the normal equations. Throws Error when there are no targets or the sizes
  // disagree.
  explicit Rig(Blendshapes shapes, SolveOptions options = {});
  // load_blendshapes + the constructor.
  static Rig load(const std::string& path, const std::string& mesh = "", SolveOptions options = {});

  int64_t num_vertices() const;
  int64_t num_targets() const;
  const std::vector<std::string>& names() const;
  const std::vector<std::string>& inactive() const;  // all-zero targets
  const Blendshapes& shapes() const;
  const SolveOptions& options() const;

  // Solves a whole clip: `frames` is num_frames x (V*3) floats, row-major, the first frame
  // solved from rest (no smoothness), each next one from the one before. Throws Error naming
  // `name` (e.g. the file) for a non-finite value or a width that is not the rig's.
  Solution solve(const float* frames, int64_t num_frames, int64_t width, const std::string& name = "frames") const;

  // Streaming: one frame (V*3 floats) after the previous one given to solve_next (since
  // construction or reset()); returns its K weights. The same numbers as solve() gives.
  std::vector<float> solve_next(const float* frame);
  void reset();

  // The pose of K weights: V*3 floats.
  std::vector<float> pose(const float* weights) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
  std::vector<double> previous_;  // the stream's last weights (empty: none yet)
};

}  // namespace codetalker::rig
