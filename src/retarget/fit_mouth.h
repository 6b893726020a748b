// The mouth in a fit (src/retarget/fit.cpp): the source template's lip line and the lip
// side of its vertices, the target's mouth found at the fitted source's lip line (an open
// slit, or lips joined and then cut along that line), and the lip side of every target
// vertex, so that the upper lip of the target follows the upper lip of the source and the
// lower the lower (docs/RETARGET.md).
#pragma once

#include <vector>

#include "codetalker/retarget.h"
#include "geometry/mouth.h"

namespace codetalker::retarget {

struct MouthFit {
  MouthReport report;
  geometry::Points target;                  // the target's vertices, with the cut's copies appended
  std::vector<int32_t> target_triangles;    // cut when the lips were cut
  std::vector<int32_t> copies;              // original vertex of each appended copy
  std::vector<geometry::LipSide> source_side, target_side;  // kEither everywhere when no mouth was found
};

// source: the template (its datasets' frame, y up, facing +z); fitted: it registered onto
// the target; up: the source's y in the target's frame.
MouthFit fit_mouth(const geometry::Points& source, const std::vector<int32_t>& source_triangles, const geometry::Points& fitted,
                   const geometry::Surface& target, const Eigen::Vector3d& up, bool cut);

}  // namespace codetalker::retarget
