#include "retarget/fit_region.h"

#include <algorithm>
#include <array>
#include <cstdio>

#include "codetalker/io/error.h"

namespace codetalker::retarget {

namespace {

constexpr double kElongation = 2.5;             // longest side / shortest side of a body's box
constexpr double kTopFractions[] = {0.20, 0.35};  // of the extent along the up axis: a head, a large one
constexpr size_t kMinPartVertices = 100;

std::array<double, 3> extents(const io::Mesh& m, std::array<double, 3>* low = nullptr, std::array<double, 3>* high = nullptr) {
  std::array<double, 3> lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  for (size_t i = 0; i + 2 < m.vertices.size(); i += 3)
    for (size_t c = 0; c < 3; ++c) lo[c] = std::min(lo[c], double(m.vertices[i + c])), hi[c] = std::max(hi[c], double(m.vertices[i + c]));
  if (low) *low = lo;
  if (high) *high = hi;
  return {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]};
}

std::string thousands(size_t n) {
  std::string s = std::to_string(n);
  for (int i = static_cast<int>(s.size()) - 3; i > 0; i -= 3) s.insert(static_cast<size_t>(i), ",");
  return s;
}

}  // namespace

bool may_hold_a_head(const io::Mesh& mesh) {
  const auto e = extents(mesh);
  const double longest = *std::max_element(e.begin(), e.end()), shortest = *std::min_element(e.begin(), e.end());
  return shortest > 0 && longest >= kElongation * shortest;
}

std::vector<MeshRegion> head_regions(const io::Mesh& mesh) {
  std::array<double, 3> lo, hi;
  const auto e = extents(mesh, &lo, &hi);
  const int shortest = static_cast<int>(std::min_element(e.begin(), e.end()) - e.begin());
  // Directions (axis, sign): the usual up axes first; only the two longest axes.
  std::vector<std::pair<int, int>> directions;
  for (const auto& d : {std::pair{1, 1}, {2, 1}, {1, -1}, {2, -1}, {0, 1}, {0, -1}})
    if (d.first != shortest) directions.push_back(d);
  std::vector<MeshRegion> out;
  const size_t nv = static_cast<size_t>(mesh.num_vertices());
  for (double fraction : kTopFractions)
    for (const auto& [axis, sign] : directions) {
      const double threshold = sign > 0 ? hi[static_cast<size_t>(axis)] - fraction * e[static_cast<size_t>(axis)]
                                        : lo[static_cast<size_t>(axis)] + fraction * e[static_cast<size_t>(axis)];
      std::vector<char> inside(nv);
      for (size_t i = 0; i < nv; ++i) {
        const double x = mesh.vertices[3 * i + static_cast<size_t>(axis)];
        inside[i] = sign > 0 ? x >= threshold : x <= threshold;
      }
      MeshRegion r;
      r.triangle_inside.assign(static_cast<size_t>(mesh.num_faces()), 0);
      std::vector<int32_t> index(nv, -1);
      for (size_t t = 0; t < r.triangle_inside.size(); ++t) {
        const int32_t* f = &mesh.faces[3 * t];
        if (!inside[static_cast<size_t>(f[0])] || !inside[static_cast<size_t>(f[1])] || !inside[static_cast<size_t>(f[2])]) continue;
        r.triangle_inside[t] = 1;
        for (int k = 0; k < 3; ++k) {
          int32_t& x = index[static_cast<size_t>(f[k])];
          if (x < 0) {
            x = static_cast<int32_t>(r.vertex.size());
            r.vertex.push_back(f[k]);
            for (size_t c = 0; c < 3; ++c) r.mesh.vertices.push_back(mesh.vertices[3 * static_cast<size_t>(f[k]) + c]);
          }
          r.mesh.faces.push_back(x);
        }
      }
      if (r.vertex.size() < kMinPartVertices) continue;
      char what[160];
      std::snprintf(what, sizeof what, "the top %.0f %% of the mesh along %c%c (%s of %s vertices)", 100 * fraction,
                    sign > 0 ? '+' : '-', "xyz"[axis], thousands(r.vertex.size()).c_str(), thousands(nv).c_str());
      r.description = what;
      out.push_back(std::move(r));
    }
  return out;
}

Fit fit_of_whole(Fit part, const io::Mesh& mesh, const MeshRegion& region) {
  const size_t nv = static_cast<size_t>(mesh.num_vertices()), np = region.vertex.size(), copies = part.cut_copies.size();
  size_t part_triangles = 0;
  for (char in : region.triangle_inside) part_triangles += in != 0;
  if (part.target_triangles.size() != 3 * part_triangles || part.target_rest.size() != 3 * (np + copies))
    throw Error("retarget: the fit of " + region.description + " changed its triangles");
  // The part's vertex c is the whole mesh's region.vertex[c]; its cut copy np + k the whole's nv + k.
  auto whole = [&](int32_t c) { return static_cast<size_t>(c) < np ? region.vertex[static_cast<size_t>(c)] : static_cast<int32_t>(nv + (static_cast<size_t>(c) - np)); };
  Fit f = std::move(part);
  f.target = identity_of(mesh);
  std::vector<float> rest = mesh.vertices;
  rest.insert(rest.end(), f.target_rest.begin() + static_cast<std::ptrdiff_t>(3 * np), f.target_rest.end());
  std::vector<int32_t> triangles;
  triangles.reserve(mesh.faces.size());
  size_t k = 0;  // the part's triangles are the whole's inside it, in the same order
  for (size_t t = 0; t < region.triangle_inside.size(); ++t) {
    if (!region.triangle_inside[t]) {
      triangles.insert(triangles.end(), mesh.faces.begin() + static_cast<std::ptrdiff_t>(3 * t),
                       mesh.faces.begin() + static_cast<std::ptrdiff_t>(3 * t + 3));
      continue;
    }
    for (size_t c = 0; c < 3; ++c) triangles.push_back(whole(f.target_triangles[3 * k + c]));
    ++k;
  }
  for (int32_t& c : f.cut_copies) c = whole(c);
  std::vector<int32_t> corner(3 * (nv + copies), 0);
  std::vector<float> bary(3 * (nv + copies), 0.f), offset(nv + copies, 0.f), weight(nv + copies, 0.f);
  for (size_t j = 0; j < nv + copies; ++j) bary[3 * j] = 1.f;  // outside the part: still
  for (size_t c = 0; c < np + copies; ++c) {
    const size_t j = static_cast<size_t>(whole(static_cast<int32_t>(c)));
    for (size_t e = 0; e < 3; ++e) corner[3 * j + e] = f.corner[3 * c + e], bary[3 * j + e] = f.bary[3 * c + e];
    offset[j] = f.offset[c], weight[j] = f.weight[c];
  }
  f.target_rest = std::move(rest);
  f.target_triangles = std::move(triangles);
  f.corner = std::move(corner), f.bary = std::move(bary), f.offset = std::move(offset), f.weight = std::move(weight);
  f.report.region = region.description;
  return f;
}

}  // namespace codetalker::retarget
