// Optimal-step non-rigid ICP (Amberg, Romdhani, Vetter, CVPR 2007): one affine transform
// per source vertex, neighbours' transforms kept alike by a stiffness term that a schedule
// lowers step by step, each source vertex pulled to its closest target point. Pairs whose
// target point lies on the target's open border, whose normals disagree or that are far
// apart are dropped, so parts either mesh lacks (shoulders, the back of the head, a neck)
// neither pull nor get pulled. Sparse normal equations, factorised with CHOLMOD's
// supernodal Cholesky when built with SuiteSparse, else Eigen's simplicial LDLT (the
// pattern is analysed once).
#pragma once

#include <vector>

#include "geometry/surface.h"

namespace codetalker::geometry {

struct NonrigidOptions {
  std::vector<double> stiffness = {50, 20, 10, 5, 2, 1, 0.5, 0.2};  // the schedule (alpha)
  int iterations = 2;               // per stiffness
  double max_distance = 0.1;        // pairs farther apart are dropped (units of the target diagonal)
  double min_normal_dot = 0.5;      // pairs whose normals make a larger angle are dropped
  // Whether a pair facing the other way is dropped too (the meshes' winding taken from the
  // first step's pairs): a source sheet facing backwards then does not stick to a target's front.
  bool signed_normals = false;
  double landmark_weight = 10;
};

struct NonrigidResult {
  Points vertices;   // the deformed source
  int pairs = 0;     // pairs used in the last step
};

// Deforms `source` (vertices + triangles, already similarity-aligned) onto `target`.
// landmarks: (source vertex, target point) pairs.
NonrigidResult nonrigid_icp(const Points& source, const std::vector<int32_t>& triangles, const Surface& target,
                            const NonrigidOptions& options,
                            const std::vector<std::pair<int, Eigen::Vector3d>>& landmarks = {});

}  // namespace codetalker::geometry
