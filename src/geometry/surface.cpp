#include "geometry/surface.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>

namespace codetalker::geometry {

KdTree::KdTree(const Points& points) : KdTree(points, [&] {
  std::vector<int> all(points.size());
  std::iota(all.begin(), all.end(), 0);
  return all;
}()) {}

KdTree::KdTree(const Points& points, std::vector<int> subset) : points_(&points), order_(std::move(subset)) {
  nodes_.reserve(order_.size() / 2 + 1);
  if (!order_.empty()) build(0, static_cast<int>(order_.size()), 0);
}

int KdTree::build(int begin, int end, int depth) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back({begin, end});
  if (end - begin <= 8 || depth > 64) return id;
  Eigen::Vector3d lo = (*points_)[static_cast<size_t>(order_[static_cast<size_t>(begin)])], hi = lo;
  for (int i = begin; i < end; ++i) {
    lo = lo.cwiseMin((*points_)[static_cast<size_t>(order_[static_cast<size_t>(i)])]);
    hi = hi.cwiseMax((*points_)[static_cast<size_t>(order_[static_cast<size_t>(i)])]);
  }
  int axis;
  (hi - lo).maxCoeff(&axis);
  const int mid = (begin + end) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                   [&](int a, int b) { return (*points_)[static_cast<size_t>(a)][axis] < (*points_)[static_cast<size_t>(b)][axis]; });
  const double split = (*points_)[static_cast<size_t>(order_[static_cast<size_t>(mid)])][axis];
  const int left = build(begin, mid, depth + 1), right = build(mid, end, depth + 1);
  nodes_[static_cast<size_t>(id)].axis = axis;
  nodes_[static_cast<size_t>(id)].split = split;
  nodes_[static_cast<size_t>(id)].left = left;
  nodes_[static_cast<size_t>(id)].right = right;
  return id;
}

void KdTree::search(int node, const Eigen::Vector3d& q, int k, std::vector<std::pair<double, int>>& best) const {
  const Node& n = nodes_[static_cast<size_t>(node)];
  if (n.axis < 0) {
    for (int i = n.begin; i < n.end; ++i) {
      const int p = order_[static_cast<size_t>(i)];
      const double d = ((*points_)[static_cast<size_t>(p)] - q).squaredNorm();
      if (static_cast<int>(best.size()) < k || d < best.back().first) {
        auto at = std::upper_bound(best.begin(), best.end(), std::make_pair(d, p));
        best.insert(at, {d, p});
        if (static_cast<int>(best.size()) > k) best.pop_back();
      }
    }
    return;
  }
  const double diff = q[n.axis] - n.split;
  const int first = diff < 0 ? n.left : n.right, second = diff < 0 ? n.right : n.left;
  search(first, q, k, best);
  if (static_cast<int>(best.size()) < k || diff * diff < best.back().first) search(second, q, k, best);
}

int KdTree::nearest(const Eigen::Vector3d& q, double* dist2) const {
  if (nodes_.empty()) return -1;
  std::vector<std::pair<double, int>> best;
  best.reserve(2);
  search(0, q, 1, best);
  if (dist2) *dist2 = best[0].first;
  return best[0].second;
}

std::vector<int> KdTree::k_nearest(const Eigen::Vector3d& q, int k) const {
  std::vector<int> out;
  if (nodes_.empty()) return out;
  std::vector<std::pair<double, int>> best;
  best.reserve(static_cast<size_t>(k) + 1);
  search(0, q, k, best);
  for (const auto& b : best) out.push_back(b.second);
  return out;
}

Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& c, std::array<double, 3>* bary) {
  // Ericson, Real-Time Collision Detection, 5.1.5 (Voronoi regions of the triangle).
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) { *bary = {1, 0, 0}; return a; }
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) { *bary = {0, 1, 0}; return b; }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    *bary = {1 - v, v, 0};
    return a + v * ab;
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) { *bary = {0, 0, 1}; return c; }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    *bary = {1 - w, 0, w};
    return a + w * ac;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    *bary = {0, 1 - w, w};
    return b + w * (c - b);
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) { *bary = {1, 0, 0}; return a; }  // degenerate triangle
  const double v = vb / denom, w = vc / denom;
  *bary = {1 - v - w, v, w};
  return a + ab * v + ac * w;
}

Points vertex_normals(const Points& vertices, const std::vector<int32_t>& triangles) {
  Points n(vertices.size(), Eigen::Vector3d::Zero());
  for (size_t t = 0; t + 2 < triangles.size(); t += 3) {
    const auto& a = vertices[static_cast<size_t>(triangles[t])];
    const Eigen::Vector3d fn = (vertices[static_cast<size_t>(triangles[t + 1])] - a).cross(vertices[static_cast<size_t>(triangles[t + 2])] - a);
    for (int k = 0; k < 3; ++k) n[static_cast<size_t>(triangles[t + k])] += fn;
  }
  for (auto& v : n) {
    const double len = v.norm();
    v = len > 0 ? Eigen::Vector3d(v / len) : Eigen::Vector3d::Zero();
  }
  return n;
}

Surface::Surface(Points vertices, std::vector<int32_t> triangles)
    : vertices_(std::move(vertices)), triangles_(std::move(triangles)) {
  normals_ = vertex_normals(vertices_, triangles_);
  vertex_triangles_.resize(vertices_.size());
  std::map<std::pair<int, int>, int> edge_uses;
  for (size_t t = 0; t + 2 < triangles_.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles_[t + k], b = triangles_[t + (k + 1) % 3];
      vertex_triangles_[static_cast<size_t>(a)].push_back(static_cast<int>(t / 3));
      ++edge_uses[{std::min(a, b), std::max(a, b)}];
    }
  boundary_.assign(vertices_.size(), false);
  for (const auto& [e, uses] : edge_uses)
    if (uses == 1) boundary_[static_cast<size_t>(e.first)] = boundary_[static_cast<size_t>(e.second)] = true;
  if (!vertices_.empty()) {
    Eigen::Vector3d lo = vertices_[0], hi = lo;
    for (const auto& v : vertices_) lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
    diagonal_ = (hi - lo).norm();
  }
  std::vector<int> used;  // vertices of no triangle have no closest point to offer
  for (size_t v = 0; v < vertices_.size(); ++v)
    if (!vertex_triangles_[v].empty()) used.push_back(static_cast<int>(v));
  tree_ = KdTree(vertices_, std::move(used));
}

SurfacePoint Surface::closest(const Eigen::Vector3d& q) const {
  SurfacePoint best;
  best.distance = std::numeric_limits<double>::infinity();
  const std::vector<int> near = tree_.k_nearest(q, 4);
  for (int v : near)
    for (int t : vertex_triangles_[static_cast<size_t>(v)]) {
      SurfacePoint c = on_triangle(q, t);
      if (c.distance < best.distance) best = c;
    }
  return best;
}

SurfacePoint Surface::on_triangle(const Eigen::Vector3d& q, int t) const {
  SurfacePoint c;
  const int32_t* f = &triangles_[static_cast<size_t>(t) * 3];
  c.point = closest_on_triangle(q, vertices_[static_cast<size_t>(f[0])], vertices_[static_cast<size_t>(f[1])],
                                vertices_[static_cast<size_t>(f[2])], &c.bary);
  c.distance = (c.point - q).norm();
  c.triangle = t;
  const int k = static_cast<int>(std::max_element(c.bary.begin(), c.bary.end()) - c.bary.begin());
  c.on_boundary = boundary_[static_cast<size_t>(f[k])];
  return c;
}

std::vector<SurfacePoint> Surface::closest_candidates(const Eigen::Vector3d& q, double slack) const {
  std::vector<SurfacePoint> all;
  std::vector<int> seen;
  for (int v : tree_.k_nearest(q, 8))
    for (int t : vertex_triangles_[static_cast<size_t>(v)]) {
      if (std::find(seen.begin(), seen.end(), t) != seen.end()) continue;
      seen.push_back(t);
      all.push_back(on_triangle(q, t));
    }
  std::sort(all.begin(), all.end(), [](const SurfacePoint& a, const SurfacePoint& b) { return a.distance < b.distance; });
  size_t keep = 0;
  while (keep < all.size() && all[keep].distance <= all[0].distance + slack) ++keep;
  all.resize(keep);
  return all;
}

Eigen::Vector3d Surface::normal_at(const SurfacePoint& p) const {
  if (p.triangle < 0) return Eigen::Vector3d::Zero();
  const int32_t* f = &triangles_[static_cast<size_t>(p.triangle) * 3];
  Eigen::Vector3d n = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k) n += p.bary[static_cast<size_t>(k)] * normals_[static_cast<size_t>(f[k])];
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : n;
}

Points to_points(const std::vector<float>& xyz) {
  Points p(xyz.size() / 3);
  for (size_t i = 0; i < p.size(); ++i) p[i] = Eigen::Vector3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
  return p;
}

std::vector<float> to_floats(const Points& points) {
  std::vector<float> out(points.size() * 3);
  for (size_t i = 0; i < points.size(); ++i)
    for (int c = 0; c < 3; ++c) out[3 * i + static_cast<size_t>(c)] = static_cast<float>(points[i][c]);
  return out;
}

}  // namespace codetalker::geometry
