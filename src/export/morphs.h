// Morph targets of a vertex animation, for the glTF writers (src/export/gltf*.cpp): a PCA
// basis found by a blocked randomized range finder, or one target per frame; and the max
// vertex error of a reconstruction from the float32 values a file holds (docs/EXPORT.md).
#pragma once

#include <cstdint>
#include <vector>

namespace codetalker::exporter::detail {

// Bounding-box diagonal of V*3 floats.
double bbox_diagonal(const std::vector<float>& v);

// A vertex animation: num_frames × base.size() floats, absolute positions.
struct Motion {
  const float* frames;
  int64_t num_frames;
  const std::vector<float>& base;
  int64_t basis;  // -1: the fewest PCA targets within the tolerance; 0: one per frame; K: K PCA targets
};

// Morph targets and their per-frame weights, as written to the file.
struct Morphs {
  int64_t count = 0;
  std::vector<float> weights;  // T * count, frame-major (the animation sampler's output)
  std::vector<float> targets;  // count * N displacements
};

// The targets for in.basis (tolerance_abs: the max vertex error allowed, in model units).
Morphs morph_targets(const Motion& in, double tolerance_abs);

// Max over frames and vertices of |base + weights · targets - frames| (float32 values summed in double).
double max_vertex_error(const Motion& in, const Morphs& m);

}  // namespace codetalker::exporter::detail
