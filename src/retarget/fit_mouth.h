// The mouth in a fit (src/retarget/fit.cpp): the source template's lip line and the lip
// side of its vertices; the target's mouth opening found near the fitted source's; joined
// lips (no opening there) cut along the fitted source's lip line; and the lip side of every target
// vertex, so that the upper lip of the target follows the upper lip of the source and the
// lower the lower (docs/RETARGET.md).
#pragma once

#include <utility>
#include <vector>

#include "codetalker/retarget.h"
#include "geometry/mouth.h"

namespace codetalker::retarget {

// The target's mouth opening: the open border of the target nearest the fitted source's
// lip line, about as wide, split into its upper and lower lip's border (the source's up
// and across axes, in the target's frame). Not found: no such border (joined lips, or a
// source without a mouth opening).
geometry::LipLine find_target_mouth(const geometry::LipLine& source_lips, const geometry::Points& fitted_source,
                                    const geometry::Surface& target, const Eigen::Vector3d& up, const Eigen::Vector3d& across);

// Joined lips: where they meet, near the fitted source's lip line (a scan's registration may
// leave the source's mouth at the base of the nose). Across the mouth at a few points, the
// target's front profile (its section by the plane across the mouth there, the front-most
// point per height; `forward`: the source's +z in the target's frame) within half the
// mouth's width above and below the line; the lips' junction is the profile's deepest
// groove, lower than the profile on both sides (the nose's base is a step, the chin's groove
// shallower). Landmarks for the registration: the source's upper and lower lip border vertex
// at each point, both to the junction's point; none where no groove is clear (a flat seam:
// the line is taken as it is).
std::vector<std::pair<int, Eigen::Vector3d>> lip_junction_landmarks(const geometry::LipLine& source_lips,
                                                                    const geometry::Points& source,
                                                                    const geometry::Points& fitted,
                                                                    const geometry::Surface& target, const Eigen::Vector3d& up,
                                                                    const Eigen::Vector3d& forward);

struct MouthFit {
  MouthReport report;
  geometry::Points target;                  // the target's vertices, with the cut's copies appended
  std::vector<int32_t> target_triangles;    // cut when the lips were cut
  std::vector<int32_t> copies;              // original vertex of each appended copy
  std::vector<geometry::LipSide> source_side, target_side;  // kEither everywhere when no mouth was found
};

// source: the template (its datasets' frame, y up, facing +z) and source_lips its lip
// line; fitted: it registered onto the target; target_lips: find_target_mouth's answer;
// up: the source's y in the target's frame.
MouthFit fit_mouth(const geometry::Points& source, const std::vector<int32_t>& source_triangles,
                   const geometry::LipLine& source_lips, const geometry::Points& fitted, const geometry::Surface& target,
                   const geometry::LipLine& target_lips, const Eigen::Vector3d& up, bool cut);

}  // namespace codetalker::retarget
