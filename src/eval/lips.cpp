#include "codetalker/eval/lips.h"

#include <algorithm>
#include <cmath>
#include <deque>

#include "codetalker/eval/region.h"
#include "codetalker/io/error.h"

namespace codetalker::eval {

LipPair default_lip_pair(int64_t num_vertices) {
  if (num_vertices == 5023) return {3531, 3504};
  if (num_vertices == 23370) return {10441, 12933};
  return {};
}

LipPair find_lip_pair(const io::Mesh& mesh, const std::vector<int64_t>& region, double midline_tol, int min_hops) {
  const int64_t n = mesh.num_vertices();
  check_region(region, n, "lip region");
  if (region.empty()) throw Error("find_lip_pair: empty region");
  std::vector<std::vector<int32_t>> adj(static_cast<size_t>(n));
  for (size_t f = 0; f + 2 < mesh.faces.size(); f += 3)
    for (int k = 0; k < 3; ++k) {
      int32_t a = mesh.faces[f + k], b = mesh.faces[f + (k + 1) % 3];
      adj[static_cast<size_t>(a)].push_back(b);
      adj[static_cast<size_t>(b)].push_back(a);
    }
  const auto& V = mesh.vertices;
  std::vector<double> xs;
  for (int64_t v : region) xs.push_back(V[static_cast<size_t>(3 * v)]);
  std::nth_element(xs.begin(), xs.begin() + xs.size() / 2, xs.end());
  // numpy's median of an even count averages the two middle values
  double cx = xs[xs.size() / 2];
  if (xs.size() % 2 == 0) cx = 0.5 * (cx + *std::max_element(xs.begin(), xs.begin() + xs.size() / 2));
  double xmin = INFINITY, xmax = -INFINITY;
  for (int64_t v = 0; v < n; ++v) {
    xmin = std::min<double>(xmin, V[static_cast<size_t>(3 * v)]);
    xmax = std::max<double>(xmax, V[static_cast<size_t>(3 * v)]);
  }
  const double tol = midline_tol * (xmax - xmin);
  std::vector<int64_t> mid;
  for (int64_t v : region)
    if (std::fabs(V[static_cast<size_t>(3 * v)] - cx) < tol) mid.push_back(v);
  std::sort(mid.begin(), mid.end());
  std::vector<int> hops(static_cast<size_t>(n), -1);
  double best = INFINITY;
  LipPair p;
  for (int64_t u : mid) {
    // vertices within min_hops-1 edges of u (too close on the surface to be on the other lip)
    std::vector<int64_t> touched{u};
    std::deque<int64_t> q{u};
    hops[static_cast<size_t>(u)] = 0;
    while (!q.empty()) {
      int64_t a = q.front();
      q.pop_front();
      if (hops[static_cast<size_t>(a)] >= min_hops - 1) continue;
      for (int32_t b : adj[static_cast<size_t>(a)])
        if (hops[static_cast<size_t>(b)] < 0) {
          hops[static_cast<size_t>(b)] = hops[static_cast<size_t>(a)] + 1;
          touched.push_back(b);
          q.push_back(b);
        }
    }
    for (int64_t v : mid) {
      if (v <= u || hops[static_cast<size_t>(v)] >= 0) continue;
      double d = 0;
      for (int k = 0; k < 3; ++k) {
        double e = double(V[static_cast<size_t>(3 * u + k)]) - V[static_cast<size_t>(3 * v + k)];
        d += e * e;
      }
      if (d < best) {
        best = d;
        p = {u, v};
      }
    }
    for (int64_t t : touched) hops[static_cast<size_t>(t)] = -1;
  }
  if (p.upper < 0) throw Error("find_lip_pair: no midline vertex pair at least " + std::to_string(min_hops) +
                               " edges apart in the region");
  if (V[static_cast<size_t>(3 * p.upper + 1)] < V[static_cast<size_t>(3 * p.lower + 1)]) std::swap(p.upper, p.lower);
  return p;
}

std::vector<double> lip_distance(const Motion& m, const LipPair& p) {
  if (p.upper < 0 || p.lower < 0 || p.upper >= m.vertices || p.lower >= m.vertices)
    throw Error("lip distance: vertices " + std::to_string(p.upper) + "/" + std::to_string(p.lower) +
                " out of range for " + std::to_string(m.vertices) + " vertices");
  std::vector<double> d(static_cast<size_t>(m.frames));
  for (int64_t t = 0; t < m.frames; ++t) {
    const float* f = m.frame(t);
    double s = 0;
    for (int k = 0; k < 3; ++k) {
      double e = double(f[3 * p.upper + k]) - f[3 * p.lower + k];
      s += e * e;
    }
    d[static_cast<size_t>(t)] = std::sqrt(s);
  }
  return d;
}

}  // namespace codetalker::eval
