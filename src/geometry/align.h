// Similarity alignment (scale, rotation, translation) of one surface onto another, with no
// user input: principal axes give 24 candidate orientations (every proper signed
// permutation of the axes, so a flipped principal axis is tried, not assumed), each
// refined by trimmed similarity ICP in both directions; the candidate with the smallest
// trimmed residual wins. Landmark pairs, when given, replace the search.
#pragma once

#include <Eigen/Core>

#include <vector>

#include "geometry/surface.h"

namespace codetalker::geometry {

struct Similarity {
  double scale = 1;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Vector3d apply(const Eigen::Vector3d& p) const { return scale * (rotation * p) + translation; }
  Similarity inverse() const;
};

// Least-squares similarity mapping src onto dst (Umeyama 1991), optional weights;
// scaling = false: the rigid motion (scale 1).
Similarity fit_similarity(const Points& src, const Points& dst, const std::vector<double>* weights = nullptr,
                          bool scaling = true);

struct AlignResult {
  Similarity transform;   // source -> target
  double residual = 0;    // trimmed mean distance, in target units
  int candidate = -1;     // which of the 24 orientations won
};

// The `count` best of the 24 orientations, best first (by the overlap of the two surfaces
// once each is refined), more than 30 degrees apart, each polished by a finer ICP.
std::vector<AlignResult> align_candidates(const Surface& source, const Surface& target, int count);

// Both meshes as glTF and the model's datasets store heads (y up, facing +z): extents
// along `size_axis` alike (1: heights; 0: widths, for a face mask against a head with a
// neck), nose tips (frontmost points) together, then the ICP.
AlignResult align_conventional(const Surface& source, const Surface& target, int size_axis);

// `source` onto `target`. landmarks: pairs (source point, target point); three or more
// fix the initial transform instead of the orientation search.
AlignResult align_similarity(const Surface& source, const Surface& target,
                             const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& landmarks = {});

// Similarity ICP from `initial` with pairs source -> target (kForward), target -> source
// (kBackward) or both, each direction trimmed to its closest `keep` fraction. *residual:
// the larger of the two directions' trimmed mean distances.
constexpr int kForward = 1, kBackward = 2;
Similarity refine_similarity(const Points& source_sample, const Surface& source, const Points& target_sample,
                             const Surface& target, Similarity initial, int iterations, double keep, double* residual,
                             int directions);

}  // namespace codetalker::geometry
