#include "geometry/mouth.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <numeric>
#include <queue>

namespace codetalker::geometry {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

}  // namespace

std::vector<std::vector<int>> adjacency(const std::vector<int32_t>& triangles, size_t n) {
  std::vector<std::vector<int>> adj(n);
  for (size_t t = 0; t + 2 < triangles.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles[t + static_cast<size_t>(k)], b = triangles[t + static_cast<size_t>((k + 1) % 3)];
      adj[static_cast<size_t>(a)].push_back(b), adj[static_cast<size_t>(b)].push_back(a);
    }
  for (auto& a : adj) std::sort(a.begin(), a.end()), a.erase(std::unique(a.begin(), a.end()), a.end());
  return adj;
}

namespace {

// `n` points along the polyline through `pts`, evenly by length.
Points resample(const Points& pts, int n) {
  std::vector<double> at(pts.size(), 0);
  for (size_t i = 1; i < pts.size(); ++i) at[i] = at[i - 1] + (pts[i] - pts[i - 1]).norm();
  Points out;
  size_t seg = 1;
  for (int k = 0; k < n; ++k) {
    const double s = at.back() * k / (n - 1);
    while (seg + 1 < pts.size() && at[seg] < s) ++seg;
    const double len = at[seg] - at[seg - 1];
    const double u = len > 0 ? std::clamp((s - at[seg - 1]) / len, 0.0, 1.0) : 0.0;
    out.push_back((1 - u) * pts[seg - 1] + u * pts[seg]);
  }
  return out;
}

}  // namespace

std::vector<double> distances_from(const Points& v, const std::vector<std::vector<int>>& adj, const std::vector<int>& seeds,
                                   double radius, std::vector<int>* nearest_seed) {
  std::vector<double> d(v.size(), kInf);
  if (nearest_seed) nearest_seed->assign(v.size(), -1);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  for (int s : seeds) {
    d[static_cast<size_t>(s)] = 0, queue.push({0, s});
    if (nearest_seed) (*nearest_seed)[static_cast<size_t>(s)] = s;
  }
  while (!queue.empty()) {
    const auto [dist, a] = queue.top();
    queue.pop();
    if (dist > d[static_cast<size_t>(a)]) continue;
    for (int b : adj[static_cast<size_t>(a)]) {
      const double nd = dist + (v[static_cast<size_t>(a)] - v[static_cast<size_t>(b)]).norm();
      if (nd < d[static_cast<size_t>(b)] && nd <= radius) {
        d[static_cast<size_t>(b)] = nd, queue.push({nd, b});
        if (nearest_seed) (*nearest_seed)[static_cast<size_t>(b)] = (*nearest_seed)[static_cast<size_t>(a)];
      }
    }
  }
  return d;
}

std::vector<std::vector<int>> boundary_loops(const std::vector<int32_t>& triangles, size_t num_vertices) {
  std::map<std::pair<int, int>, int> uses;  // undirected edge -> count
  for (size_t t = 0; t + 2 < triangles.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles[t + static_cast<size_t>(k)], b = triangles[t + static_cast<size_t>((k + 1) % 3)];
      ++uses[{std::min(a, b), std::max(a, b)}];
    }
  std::multimap<int, int> next;  // directed border edges, as their triangle winds them
  for (size_t t = 0; t + 2 < triangles.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles[t + static_cast<size_t>(k)], b = triangles[t + static_cast<size_t>((k + 1) % 3)];
      if (uses[{std::min(a, b), std::max(a, b)}] == 1) next.insert({a, b});
    }
  std::vector<std::vector<int>> loops;
  while (!next.empty()) {
    std::vector<int> loop = {next.begin()->first};
    int at = next.begin()->second;
    next.erase(next.begin());
    while (at != loop.front() && loop.size() <= num_vertices) {
      auto it = next.find(at);
      if (it == next.end()) break;  // a non-manifold border: keep what was walked
      loop.push_back(at);
      at = it->second;
      next.erase(it);
    }
    if (loop.size() >= 3) loops.push_back(std::move(loop));
  }
  return loops;
}

LipLine find_template_mouth(const Points& v, const std::vector<int32_t>& triangles) {
  LipLine line;
  if (v.empty()) return line;
  Eigen::Vector3d lo = v[0], hi = v[0];
  for (const auto& p : v) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double width = hi.x() - lo.x(), mid_x = 0.5 * (lo.x() + hi.x()), mid_z = 0.5 * (lo.z() + hi.z());
  const std::vector<int>* best = nullptr;
  double best_z = -kInf;
  const auto loops = boundary_loops(triangles, v.size());
  for (const auto& loop : loops) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    double x0 = kInf, x1 = -kInf;
    for (int i : loop) c += v[static_cast<size_t>(i)], x0 = std::min(x0, v[static_cast<size_t>(i)].x()), x1 = std::max(x1, v[static_cast<size_t>(i)].x());
    c /= static_cast<double>(loop.size());
    const double w = x1 - x0;
    if (std::abs(c.x() - mid_x) > 0.1 * width || w < 0.1 * width || w > 0.6 * width || c.z() < mid_z) continue;
    if (c.z() > best_z) best_z = c.z(), best = &loop;
  }
  if (!best) return line;
  return split_loop(*best, v, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY());
}

LipLine split_loop(const std::vector<int>& loop, const Points& v, const Eigen::Vector3d& across, const Eigen::Vector3d& up) {
  LipLine line;
  size_t l = 0, r = 0;
  for (size_t k = 1; k < loop.size(); ++k) {
    if (v[static_cast<size_t>(loop[k])].dot(across) < v[static_cast<size_t>(loop[l])].dot(across)) l = k;
    if (v[static_cast<size_t>(loop[k])].dot(across) > v[static_cast<size_t>(loop[r])].dot(across)) r = k;
  }
  if (l == r) return line;
  std::vector<int> a, b;  // left -> right one way round, and the other
  for (size_t k = l;; k = (k + 1) % loop.size()) {
    a.push_back(loop[k]);
    if (k == r) break;
  }
  for (size_t k = l;; k = (k + loop.size() - 1) % loop.size()) {
    b.push_back(loop[k]);
    if (k == r) break;
  }
  auto mean_up = [&](const std::vector<int>& s) {
    double y = 0;
    for (int i : s) y += v[static_cast<size_t>(i)].dot(up);
    return y / static_cast<double>(s.size());
  };
  if (mean_up(a) < mean_up(b)) std::swap(a, b);
  line.upper = a, line.lower = b, line.left = loop[l], line.right = loop[r];
  return line;
}

Eigen::Vector3d LipLine::at(const Points& v, bool upper_lip, double s) const {
  const std::vector<int>& ids = upper_lip ? upper : lower;
  std::vector<double> len(ids.size(), 0);
  for (size_t i = 1; i < ids.size(); ++i) len[i] = len[i - 1] + (v[static_cast<size_t>(ids[i])] - v[static_cast<size_t>(ids[i - 1])]).norm();
  const double target = std::clamp(s, 0.0, 1.0) * len.back();
  size_t k = 1;
  while (k + 1 < ids.size() && len[k] < target) ++k;
  const double seg = len[k] - len[k - 1], u = seg > 0 ? std::clamp((target - len[k - 1]) / seg, 0.0, 1.0) : 0.0;
  return (1 - u) * v[static_cast<size_t>(ids[k - 1])] + u * v[static_cast<size_t>(ids[k])];
}

int LipLine::vertex_at(const Points& v, bool upper_lip, double s) const {
  const Eigen::Vector3d p = at(v, upper_lip, s);
  int best = -1;
  for (int i : upper_lip ? upper : lower)
    if (best < 0 || (v[static_cast<size_t>(i)] - p).squaredNorm() < (v[static_cast<size_t>(best)] - p).squaredNorm()) best = i;
  return best;
}

std::vector<LipSide> lip_sides_from(const Points& v, const std::vector<int32_t>& triangles, const std::vector<int>& upper,
                                    const std::vector<int>& lower, double radius, double tie) {
  std::vector<int> u, l;  // a vertex seeding both sides (a corner) seeds neither
  for (int i : upper)
    if (std::find(lower.begin(), lower.end(), i) == lower.end()) u.push_back(i);
  for (int i : lower)
    if (std::find(upper.begin(), upper.end(), i) == upper.end()) l.push_back(i);
  const auto adj = adjacency(triangles, v.size());
  const std::vector<double> du = distances_from(v, adj, u, radius), dl = distances_from(v, adj, l, radius);
  std::vector<LipSide> side(v.size(), kEither);
  for (size_t i = 0; i < v.size(); ++i) {
    if (std::isinf(du[i]) && std::isinf(dl[i])) continue;
    if (std::abs(du[i] - dl[i]) < tie) continue;
    side[i] = du[i] < dl[i] ? kUpper : kLower;
  }
  return side;
}

double Polyline::distance(const Eigen::Vector3d& p, double* t, Eigen::Vector3d* closest) const {
  double best = kInf, best_at = 0, total = 0, at = 0;
  Eigen::Vector3d best_q = points.empty() ? p : points[0];
  for (size_t i = 1; i < points.size(); ++i) total += (points[i] - points[i - 1]).norm();
  for (size_t i = 0; i + 1 < points.size() || (points.size() == 1 && i == 0); ++i) {
    const Eigen::Vector3d a = points[i], b = points.size() > 1 ? points[i + 1] : points[i];
    const Eigen::Vector3d ab = b - a;
    const double len2 = ab.squaredNorm();
    const double u = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
    const Eigen::Vector3d q = a + u * ab;
    const double d = (p - q).norm();
    if (d < best) best = d, best_q = q, best_at = at + u * std::sqrt(len2);
    at += std::sqrt(len2);
  }
  if (t) *t = total > 0 ? best_at / total : 0;
  if (closest) *closest = best_q;
  return best;
}

bool lips_joined(const Surface& target, const Polyline& line, const Eigen::Vector3d& up, double near) {
  // At a few points of the middle of the line: are vertices just above and just below it
  // close along the surface (one sheet), or only by a detour round a corner or through
  // the inside of the mouth (an opening between them)?
  const Points& v = target.vertices();
  const auto adj = adjacency(target.triangles(), v.size());
  int joined = 0, probes = 0;
  for (double t : {0.35, 0.5, 0.65}) {
    const Points mid = resample(line.points, 101);
    const Eigen::Vector3d c = mid[static_cast<size_t>(std::lround(t * 100))];
    std::vector<int> above, below;
    for (size_t i = 0; i < v.size(); ++i) {
      const Eigen::Vector3d d = v[i] - c;
      if (d.norm() > near) continue;
      const double h = d.dot(up);
      if (h > near / 3) above.push_back(static_cast<int>(i));
      if (h < -near / 3) below.push_back(static_cast<int>(i));
    }
    if (above.empty() || below.empty()) continue;
    ++probes;
    const std::vector<double> d = distances_from(v, adj, above, 2 * near);
    bool reached = false;
    for (int i : below) reached = reached || !std::isinf(d[static_cast<size_t>(i)]);
    joined += reached;
  }
  return probes > 0 && 2 * joined > probes;
}

std::vector<int> cut_along(Points& v, std::vector<int32_t>& triangles, const Polyline& line, const Eigen::Vector3d& up,
                           double near, std::vector<int32_t>* copies) {
  const size_t n = v.size();
  auto nearest = [&](const Eigen::Vector3d& p) {
    size_t best = 0;
    for (size_t i = 1; i < n; ++i)
      if ((v[i] - p).squaredNorm() < (v[best] - p).squaredNorm()) best = i;
    return static_cast<int>(best);
  };
  const int start = nearest(line.points.front()), end = nearest(line.points.back());
  if (start == end) return {};
  // Shortest path whose edges pay for straying from the line (within `near` of it only).
  const auto adj = adjacency(triangles, n);
  const double stray = 0.1 * near;
  std::vector<double> cost(n, kInf);
  std::vector<int> from(n, -1);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  cost[static_cast<size_t>(start)] = 0, queue.push({0, start});
  while (!queue.empty()) {
    const auto [c, a] = queue.top();
    queue.pop();
    if (c > cost[static_cast<size_t>(a)]) continue;
    if (a == end) break;
    for (int b : adj[static_cast<size_t>(a)]) {
      const double off = line.distance(0.5 * (v[static_cast<size_t>(a)] + v[static_cast<size_t>(b)]));
      if (off > near) continue;
      const double nc = c + (v[static_cast<size_t>(a)] - v[static_cast<size_t>(b)]).norm() * (1 + (off / stray) * (off / stray));
      if (nc < cost[static_cast<size_t>(b)]) cost[static_cast<size_t>(b)] = nc, from[static_cast<size_t>(b)] = a, queue.push({nc, b});
    }
  }
  if (from[static_cast<size_t>(end)] < 0) return {};
  std::vector<int> path = {end};
  while (path.back() != start) path.push_back(from[static_cast<size_t>(path.back())]);
  std::reverse(path.begin(), path.end());

  // The triangles on each side of every path edge: the one whose third vertex is lower is
  // on the lower lip's side.
  const size_t nt = triangles.size() / 3;
  std::vector<std::vector<int>> around(n);  // triangles of each vertex
  for (size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) around[static_cast<size_t>(triangles[3 * t + static_cast<size_t>(k)])].push_back(static_cast<int>(t));
  auto has = [&](size_t t, int a) {
    return triangles[3 * t] == a || triangles[3 * t + 1] == a || triangles[3 * t + 2] == a;
  };
  std::vector<int8_t> lower_seed(nt, 0);  // +1 lower side of a path edge, -1 upper side
  for (size_t k = 0; k + 1 < path.size(); ++k) {
    const int a = path[k], b = path[k + 1];
    const Eigen::Vector3d m = 0.5 * (v[static_cast<size_t>(a)] + v[static_cast<size_t>(b)]);
    for (int t : around[static_cast<size_t>(a)]) {
      if (!has(static_cast<size_t>(t), b)) continue;
      int third = -1;
      for (int c = 0; c < 3; ++c) {
        const int x = triangles[3 * static_cast<size_t>(t) + static_cast<size_t>(c)];
        if (x != a && x != b) third = x;
      }
      lower_seed[static_cast<size_t>(t)] = (v[static_cast<size_t>(third)] - m).dot(up) < 0 ? 1 : -1;
    }
  }
  // Around every inner path vertex, its triangles in groups that meet across edges other
  // than the path's; a group holding more lower-side triangles moves onto the copy.
  for (size_t k = 1; k + 1 < path.size(); ++k) {
    const int p = path[k], prev = path[k - 1], next = path[k + 1];
    const std::vector<int>& tris = around[static_cast<size_t>(p)];
    std::vector<int> group(tris.size());
    std::iota(group.begin(), group.end(), 0);
    std::function<int(int)> root = [&](int i) { return group[static_cast<size_t>(i)] == i ? i : group[static_cast<size_t>(i)] = root(group[static_cast<size_t>(i)]); };
    for (size_t i = 0; i < tris.size(); ++i)
      for (size_t j = i + 1; j < tris.size(); ++j)
        for (int c = 0; c < 3; ++c) {
          const int w = triangles[3 * static_cast<size_t>(tris[i]) + static_cast<size_t>(c)];
          if (w == p || w == prev || w == next || !has(static_cast<size_t>(tris[j]), w)) continue;
          group[static_cast<size_t>(root(static_cast<int>(i)))] = root(static_cast<int>(j));
        }
    std::map<int, int> vote;
    for (size_t i = 0; i < tris.size(); ++i) vote[root(static_cast<int>(i))] += lower_seed[static_cast<size_t>(tris[i])];
    if (vote.size() < 2) continue;  // nothing to separate here
    const int copy = static_cast<int>(v.size());
    bool moved = false;
    for (size_t i = 0; i < tris.size(); ++i) {
      if (vote[root(static_cast<int>(i))] <= 0) continue;
      for (int c = 0; c < 3; ++c) {
        int32_t& x = triangles[3 * static_cast<size_t>(tris[i]) + static_cast<size_t>(c)];
        if (x == p) x = copy, moved = true;
      }
    }
    if (moved) v.push_back(v[static_cast<size_t>(p)]), copies->push_back(p);
  }
  return path;
}

}  // namespace codetalker::geometry
