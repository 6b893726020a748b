#include "retarget/fit_mouth.h"

#include <algorithm>
#include <cmath>
#include <map>

namespace codetalker::retarget {

namespace {

using geometry::LipSide;
using geometry::Points;

// Fractions of the mouth's width (corner to corner): how far from the lip line lip sides
// are decided (the lips, the chin's top, the nose's base), the band where the two sides
// are too close to tell (the corners), how far a target vertex must lie above or below
// the line to seed its side, the neighbourhood the joined-lips probe and the cut look at.
constexpr double kSideRadius = 0.4, kTie = 0.03, kSeedHeight = 0.08, kJoinedProbe = 0.25, kCutBand = 0.15;
// The target's opening: its centre this near the fitted source's (fraction of the width),
// its width within this factor of the source's.
// its border on average this near the fitted lip line.
constexpr double kMouthOffset = 0.5, kMouthWidthFactor = 2.0, kMouthDepth = 0.25;
// Cut lips: the corners (this fraction of the line at each end) are not separated.
constexpr double kCutCorner = 0.05;

// The lip line halfway between the upper and the lower lip's border (they coincide where
// the lips meet at rest), corner to corner, in positions v.
geometry::Polyline midline(const geometry::LipLine& lips, const Points& v) {
  geometry::Polyline line;
  for (int k = 0; k <= 40; ++k) line.points.push_back(0.5 * (lips.at(v, true, k / 40.0) + lips.at(v, false, k / 40.0)));
  return line;
}

double width_of(const geometry::LipLine& lips, const Points& v) {
  return (v[static_cast<size_t>(lips.left)] - v[static_cast<size_t>(lips.right)]).norm();
}

// Joined lips may be one sheet behind their seam too (BIWI.ply: the lips' inner walls meet
// in a bag behind the cut): wherever an upper-lip and a lower-lip vertex still share a
// triangle, the triangle keeps the side of most of its vertices and its vertex of the other
// side is replaced by a copy on its side (one per vertex and side), so no triangle spans the
// opened lips. `originals`: the target's own vertex count (copies refer to originals).
void separate_sides(MouthFit& m, int originals) {
  std::map<std::pair<int, LipSide>, int> copy_of;
  for (size_t t = 0; t + 2 < m.target_triangles.size(); t += 3) {
    int nu = 0, nl = 0;
    for (size_t k = 0; k < 3; ++k) {
      const LipSide s = m.target_side[static_cast<size_t>(m.target_triangles[t + k])];
      nu += s == geometry::kUpper, nl += s == geometry::kLower;
    }
    if (nu == 0 || nl == 0) continue;
    const LipSide keep = nu >= nl ? geometry::kUpper : geometry::kLower, other = keep == geometry::kUpper ? geometry::kLower : geometry::kUpper;
    for (size_t k = 0; k < 3; ++k) {
      int32_t& x = m.target_triangles[t + k];
      if (m.target_side[static_cast<size_t>(x)] != other) continue;
      auto [it, added] = copy_of.try_emplace({x, keep}, static_cast<int>(m.target.size()));
      if (added) {
        m.target.push_back(m.target[static_cast<size_t>(x)]);
        m.copies.push_back(x < originals ? x : m.copies[static_cast<size_t>(x - originals)]);
        m.target_side.push_back(keep);
      }
      x = it->second;
    }
  }
  m.report.cut_vertices = static_cast<int64_t>(m.copies.size());
}

}  // namespace

geometry::LipLine find_target_mouth(const geometry::LipLine& source_lips, const Points& fitted, const geometry::Surface& target,
                                    const Eigen::Vector3d& up, const Eigen::Vector3d& across) {
  if (!source_lips.found()) return {};
  const Points& v = target.vertices();
  const double width = width_of(source_lips, fitted);
  const Eigen::Vector3d centre = 0.5 * (fitted[static_cast<size_t>(source_lips.left)] + fitted[static_cast<size_t>(source_lips.right)]);
  const geometry::Polyline line = midline(source_lips, fitted);
  geometry::LipLine best;
  double best_offset = kMouthOffset * width;
  for (const auto& loop : geometry::boundary_loops(target.triangles(), v.size())) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    double lo = 1e300, hi = -1e300;
    for (int i : loop) c += v[static_cast<size_t>(i)], lo = std::min(lo, v[static_cast<size_t>(i)].dot(across)), hi = std::max(hi, v[static_cast<size_t>(i)].dot(across));
    c /= static_cast<double>(loop.size());
    const double offset = (c - centre).norm();
    if (offset >= best_offset || hi - lo < width / kMouthWidthFactor || hi - lo > width * kMouthWidthFactor) continue;
    double off_line = 0;  // an opening at the lip line, not one inside the mouth behind joined lips
    for (int i : loop) off_line += line.distance(v[static_cast<size_t>(i)]);
    if (off_line / static_cast<double>(loop.size()) > kMouthDepth * width) continue;
    const geometry::LipLine lips = geometry::split_loop(loop, v, across, up);
    if (lips.found()) best = lips, best_offset = offset;
  }
  return best;
}

std::vector<std::pair<int, Eigen::Vector3d>> lip_junction_landmarks(const geometry::LipLine& source_lips, const Points& source,
                                                                    const Points& fitted, const geometry::Surface& target,
                                                                    const Eigen::Vector3d& up, const Eigen::Vector3d& forward) {
  std::vector<std::pair<int, Eigen::Vector3d>> out;
  if (!source_lips.found()) return out;
  const Points& v = target.vertices();
  const std::vector<int32_t>& tri = target.triangles();
  const geometry::Polyline line = midline(source_lips, fitted);
  const double width = (line.points.front() - line.points.back()).norm();
  const Eigen::Vector3d across = (line.points.back() - line.points.front()).normalized();
  // Profile bins, the notch's half width, the least depth a junction has, all in widths.
  constexpr double kBin = 0.02, kHalf = 0.08, kMinDepth = 0.015, kReach = 0.5;
  const int bins = static_cast<int>(2 * kReach / kBin), half = static_cast<int>(kHalf / kBin);
  for (double s : {0.3, 0.5, 0.7}) {
    const Eigen::Vector3d q = 0.5 * (source_lips.at(fitted, true, s) + source_lips.at(fitted, false, s));
    // The target's section by the plane through q across the mouth: its front-most point per height.
    std::vector<double> front(static_cast<size_t>(bins), -1e300);
    std::vector<Eigen::Vector3d> point(static_cast<size_t>(bins));
    for (size_t t = 0; t + 2 < tri.size(); t += 3) {
      const Eigen::Vector3d* p[3];
      double side[3];
      for (size_t k = 0; k < 3; ++k) p[k] = &v[static_cast<size_t>(tri[t + k])], side[k] = (*p[k] - q).dot(across);
      if ((*p[0] - q).norm() > 2 * kReach * width) continue;
      Eigen::Vector3d ends[2];
      int n = 0;
      for (size_t k = 0; k < 3 && n < 2; ++k) {
        const size_t l = (k + 1) % 3;
        if ((side[k] < 0) != (side[l] < 0)) ends[n++] = *p[k] + (*p[l] - *p[k]) * (side[k] / (side[k] - side[l]));
      }
      if (n < 2) continue;
      // The segment's points at the heights of the bins it spans (a steep one spans several).
      const double h0 = (ends[0] - q).dot(up) / width, h1 = (ends[1] - q).dot(up) / width;
      const int b0 = static_cast<int>(std::floor((std::min(h0, h1) + kReach) / kBin)),
                b1 = static_cast<int>(std::floor((std::max(h0, h1) + kReach) / kBin));
      for (int b = std::max(b0, 0); b <= std::min(b1, bins - 1); ++b) {
        const double h = std::clamp((b + 0.5) * kBin - kReach, std::min(h0, h1), std::max(h0, h1));
        const double a = h1 == h0 ? 0.0 : (h - h0) / (h1 - h0);
        const Eigen::Vector3d x = ends[0] + a * (ends[1] - ends[0]);
        if ((x - q).dot(forward) > front[static_cast<size_t>(b)]) front[static_cast<size_t>(b)] = (x - q).dot(forward), point[static_cast<size_t>(b)] = x;
      }
    }
    int best = -1;
    double best_depth = kMinDepth * width;
    for (int b = half; b + half < bins; ++b) {
      const size_t i = static_cast<size_t>(b), lo = i - static_cast<size_t>(half), hi = i + static_cast<size_t>(half);
      if (front[i] < -1e299 || front[lo] < -1e299 || front[hi] < -1e299) continue;
      const double depth = std::min(front[lo], front[hi]) - front[i];  // a groove: higher on both sides
      if (depth > best_depth) best_depth = depth, best = b;
    }
    if (best < 0) continue;
    const Eigen::Vector3d junction = point[static_cast<size_t>(best)];
    out.emplace_back(source_lips.vertex_at(source, true, s), junction);
    out.emplace_back(source_lips.vertex_at(source, false, s), junction);
  }
  return out;
}

MouthFit fit_mouth(const Points& source, const std::vector<int32_t>& source_triangles, const geometry::LipLine& lips,
                   const Points& fitted, const geometry::Surface& target, const geometry::LipLine& target_lips,
                   const Eigen::Vector3d& up, bool cut) {
  MouthFit m;
  m.target = target.vertices();
  m.target_triangles = target.triangles();
  m.source_side.assign(source.size(), geometry::kEither);
  m.target_side.assign(m.target.size(), geometry::kEither);
  if (!lips.found()) return m;  // a template without a mouth opening: nearest points only
  const double source_width = width_of(lips, source);
  m.source_side = geometry::lip_sides_from(source, source_triangles, lips.upper, lips.lower, kSideRadius * source_width,
                                           kTie * source_width);

  const geometry::Polyline line = midline(lips, fitted);
  const double width = (line.points.front() - line.points.back()).norm();
  m.report.width = 100 * width / target.diagonal();
  // Seeds of the target's sides: its opening's two borders, else (joined lips) the cut's
  // two sides; and the vertices clearly above or below the fitted lip line (between its
  // corners). The rest near the mouth take the side nearer along the target's surface,
  // which an opening (or the cut) separates.
  // Lips joined along the line hide any opening found behind them (a scan's inner-mouth
  // border): the slit is cut along the line then, not taken from that border.
  std::vector<int> above, below;
  const bool joined = geometry::lips_joined(target, line, up, kJoinedProbe * width);
  if (target_lips.found() && !joined) {
    m.report.state = "open slit";
    above = target_lips.upper, below = target_lips.lower;
  } else if (!joined) {
    m.report.state = "open slit";  // lips apart, their opening's border away from the line
  } else {
    m.report.state = "lips joined";
    m.report.not_cut = cut ? "no path of the target's edges follows the fitted lip line" : "--no-cut";
    if (cut) {
      const std::vector<int> path = geometry::cut_along(m.target, m.target_triangles, line, up, kCutBand * width, &m.copies);
      m.report.cut = !m.copies.empty();
      if (m.report.cut) m.report.not_cut.clear();
      m.report.cut_vertices = static_cast<int64_t>(m.copies.size());
      for (size_t k = 1; k + 1 < path.size(); ++k) above.push_back(path[k]);  // the originals keep the upper side
      for (int32_t k = 0; k < static_cast<int32_t>(m.copies.size()); ++k) below.push_back(static_cast<int>(target.vertices().size()) + k);
    }
  }
  for (size_t j = 0; j < m.target.size(); ++j) {
    double t = 0;
    Eigen::Vector3d q;
    if (line.distance(m.target[j], &t, &q) > kSideRadius * width || t < 0.03 || t > 0.97) continue;
    const double h = (m.target[j] - q).dot(up);
    if (h > kSeedHeight * width) above.push_back(static_cast<int>(j));
    if (h < -kSeedHeight * width) below.push_back(static_cast<int>(j));
  }
  // Cut lips are separated where their sides meet (separate_sides): no tie to leave between
  // them but at the corners.
  m.target_side = geometry::lip_sides_from(m.target, m.target_triangles, above, below, kSideRadius * width,
                                           m.report.cut ? 0.0 : kTie * width);
  for (size_t j = 0; j < m.target.size(); ++j) {  // only near the mouth
    double t = 0;
    if (line.distance(m.target[j], &t) > kSideRadius * width || (m.report.cut && (t < kCutCorner || t > 1 - kCutCorner)))
      m.target_side[j] = geometry::kEither;
  }
  if (m.report.cut) separate_sides(m, static_cast<int>(target.vertices().size()));
  for (LipSide s : m.target_side) m.report.upper += s == geometry::kUpper, m.report.lower += s == geometry::kLower;
  return m;
}

}  // namespace codetalker::retarget
