#include "retarget/fit_mouth.h"

#include <algorithm>
#include <cmath>

namespace codetalker::retarget {

namespace {

using geometry::LipSide;
using geometry::Points;

// Fractions of the mouth's width (corner to corner): how far from the lip line lip sides
// are decided (the lips, the chin's top, the nose's base), the band where the two sides
// are too close to tell (the corners), how far a target vertex must lie above or below
// the line to seed its side, the neighbourhood the joined-lips probe and the cut look at.
constexpr double kSideRadius = 0.4, kTie = 0.03, kSeedHeight = 0.08, kJoinedProbe = 0.12, kCutBand = 0.15;

// The lip line between the upper and the lower lip's borders (they coincide where the lips
// meet at rest), corner to corner, in the fitted source's positions.
geometry::Polyline midline(const geometry::LipLine& lips, const Points& fitted) {
  auto along = [&](const std::vector<int>& ids, double s) {  // point at fraction s of the border's length
    std::vector<double> at(ids.size(), 0);
    for (size_t i = 1; i < ids.size(); ++i)
      at[i] = at[i - 1] + (fitted[static_cast<size_t>(ids[i])] - fitted[static_cast<size_t>(ids[i - 1])]).norm();
    const double target = s * at.back();
    size_t k = 1;
    while (k + 1 < ids.size() && at[k] < target) ++k;
    const double len = at[k] - at[k - 1], u = len > 0 ? std::clamp((target - at[k - 1]) / len, 0.0, 1.0) : 0.0;
    return Eigen::Vector3d((1 - u) * fitted[static_cast<size_t>(ids[k - 1])] + u * fitted[static_cast<size_t>(ids[k])]);
  };
  geometry::Polyline line;
  for (int k = 0; k <= 40; ++k) line.points.push_back(0.5 * (along(lips.upper, k / 40.0) + along(lips.lower, k / 40.0)));
  return line;
}

}  // namespace

MouthFit fit_mouth(const Points& source, const std::vector<int32_t>& source_triangles, const Points& fitted,
                   const geometry::Surface& target, const Eigen::Vector3d& up, bool cut) {
  MouthFit m;
  m.target = target.vertices();
  m.target_triangles = target.triangles();
  m.source_side.assign(source.size(), geometry::kEither);
  m.target_side.assign(m.target.size(), geometry::kEither);
  const geometry::LipLine lips = geometry::find_template_mouth(source, source_triangles);
  if (!lips.found()) return m;  // a template without a mouth opening: nearest points only
  const double source_width = (source[static_cast<size_t>(lips.left)] - source[static_cast<size_t>(lips.right)]).norm();
  m.source_side = geometry::lip_sides_from(source, source_triangles, lips.upper, lips.lower, kSideRadius * source_width,
                                           kTie * source_width);

  const geometry::Polyline line = midline(lips, fitted);
  const double width = (line.points.front() - line.points.back()).norm();
  m.report.width = 100 * width / target.diagonal();
  const bool joined = geometry::lips_joined(target, line, up, kJoinedProbe * width);
  m.report.state = joined ? "lips joined" : "open slit";
  if (joined && cut) {
    geometry::cut_along(m.target, m.target_triangles, line, up, kCutBand * width, &m.copies);
    m.report.cut = !m.copies.empty();
    m.report.cut_vertices = static_cast<int64_t>(m.copies.size());
  }
  // Target sides: vertices clearly above or below the fitted lip line (between its
  // corners) seed them; the rest near the mouth take the side nearer along the target's
  // surface, which an opening (or the cut) separates.
  std::vector<int> above, below;
  for (size_t j = 0; j < m.target.size(); ++j) {
    double t = 0;
    Eigen::Vector3d q;
    if (line.distance(m.target[j], &t, &q) > kSideRadius * width || t < 0.03 || t > 0.97) continue;
    const double h = (m.target[j] - q).dot(up);
    if (h > kSeedHeight * width) above.push_back(static_cast<int>(j));
    if (h < -kSeedHeight * width) below.push_back(static_cast<int>(j));
  }
  m.target_side = geometry::lip_sides_from(m.target, m.target_triangles, above, below, kSideRadius * width, kTie * width);
  for (size_t j = 0; j < m.target.size(); ++j)  // only near the mouth
    if (line.distance(m.target[j]) > kSideRadius * width) m.target_side[j] = geometry::kEither;
  for (LipSide s : m.target_side) m.report.upper += s == geometry::kUpper, m.report.lower += s == geometry::kLower;
  return m;
}

}  // namespace codetalker::retarget
