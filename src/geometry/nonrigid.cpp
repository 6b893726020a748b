#include "geometry/nonrigid.h"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#ifdef CODETALKER_WITH_CHOLMOD
#include <Eigen/CholmodSupport>
#endif

#include <algorithm>
#include <set>

#include "codetalker/io/error.h"

namespace codetalker::geometry {

NonrigidResult nonrigid_icp(const Points& source, const std::vector<int32_t>& triangles, const Surface& target,
                            const NonrigidOptions& o, const std::vector<std::pair<int, Eigen::Vector3d>>& landmarks) {
  const int n = static_cast<int>(source.size());
  std::set<std::pair<int, int>> edge_set;
  for (size_t t = 0; t + 2 < triangles.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles[t + k], b = triangles[t + (k + 1) % 3];
      edge_set.insert({std::min(a, b), std::max(a, b)});
    }
  const std::vector<std::pair<int, int>> edges(edge_set.begin(), edge_set.end());
  const double diag = target.diagonal() > 0 ? target.diagonal() : 1.0;
  const double gamma = 1.0;  // weight of the translation column in the stiffness term (unit-diagonal frame)

  // The stiffness part (M (x) G)^T (M (x) G) and the data part's pattern, in 4x4 blocks; the
  // source is expressed in units of the target diagonal so the schedule is unit-free.
  auto d_of = [&](int i) {
    Eigen::Vector4d d;
    d << source[static_cast<size_t>(i)] / diag, 1.0;
    return d;
  };
  auto add_block = [](std::vector<Eigen::Triplet<double>>& t, int bi, int bj, const Eigen::Matrix4d& m) {
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) t.emplace_back(4 * bi + r, 4 * bj + c, m(r, c));
  };
  const Eigen::Matrix4d g2 = Eigen::Vector4d(1, 1, 1, gamma * gamma).asDiagonal();
  Eigen::SparseMatrix<double> stiff(4 * n, 4 * n);
  {
    std::vector<Eigen::Triplet<double>> t;
    t.reserve(edges.size() * 64);
    for (const auto& [a, b] : edges) {
      add_block(t, a, a, g2), add_block(t, b, b, g2);
      add_block(t, a, b, -g2), add_block(t, b, a, -g2);
    }
    for (int i = 0; i < n; ++i) add_block(t, i, i, Eigen::Matrix4d::Identity() * 1e-9);
    stiff.setFromTriplets(t.begin(), t.end());
  }
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(4 * n, 3);  // identity transforms
  for (int i = 0; i < n; ++i) x.block<3, 3>(4 * i, 0).setIdentity();

  // CHOLMOD's supernodal Cholesky (SuiteSparse, BLAS on the dense blocks the 4x4 vertex
  // blocks make) when built with it: several times faster than Eigen's simplicial one.
#ifdef CODETALKER_WITH_CHOLMOD
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>> solver;
#else
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
#endif
  bool analysed = false;
  NonrigidResult result;
  Points current(source.size());
  auto update_current = [&] {
    for (int i = 0; i < n; ++i) current[static_cast<size_t>(i)] = (x.block<4, 3>(4 * i, 0).transpose() * d_of(i)) * diag;
  };
  update_current();
  double winding = 0;  // +1: the meshes wind their triangles the same way, -1: the opposite ways; 0: not known yet
  for (double alpha : o.stiffness)
    for (int it = 0; it < o.iterations; ++it) {
      const Points normals = vertex_normals(current, triangles);
      std::vector<Eigen::Triplet<double>> t;
      t.reserve(static_cast<size_t>(n) * 16);
      Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(4 * n, 3);
      int pairs = 0;
      std::vector<SurfacePoint> closest(static_cast<size_t>(n));
      double agree = 0;
      for (int i = 0; i < n; ++i) {
        closest[static_cast<size_t>(i)] = target.closest(current[static_cast<size_t>(i)]);
        const SurfacePoint& c = closest[static_cast<size_t>(i)];
        if (winding == 0 && c.triangle >= 0 && c.distance <= o.max_distance * diag)
          agree += normals[static_cast<size_t>(i)].dot(target.normal_at(c));
      }
      if (winding == 0) winding = agree < 0 ? -1 : 1;
      for (int i = 0; i < n; ++i) {
        const SurfacePoint& c = closest[static_cast<size_t>(i)];
        double w = 1;
        if (c.triangle < 0 || c.on_boundary || c.distance > o.max_distance * diag) w = 0;
        // Unsigned unless asked: the two meshes may wind their triangles the opposite ways.
        const double facing = normals[static_cast<size_t>(i)].dot(target.normal_at(c));
        if (w > 0 && (o.signed_normals ? winding * facing : std::abs(facing)) < o.min_normal_dot) w = 0;
        const Eigen::Vector4d d = d_of(i);
        add_block(t, i, i, w * d * d.transpose());
        if (w > 0) rhs.block<4, 3>(4 * i, 0) += w * d * (c.point / diag).transpose(), ++pairs;
      }
      for (const auto& [v, p] : landmarks) {
        if (v < 0 || v >= n) continue;
        const Eigen::Vector4d d = d_of(v);
        const double w = o.landmark_weight * o.landmark_weight;
        add_block(t, v, v, w * d * d.transpose());
        rhs.block<4, 3>(4 * v, 0) += w * d * (p / diag).transpose();
      }
      Eigen::SparseMatrix<double> data(4 * n, 4 * n);
      data.setFromTriplets(t.begin(), t.end());
      const Eigen::SparseMatrix<double> a = alpha * alpha * stiff + data;
      if (!analysed) solver.analyzePattern(a), analysed = true;
      solver.factorize(a);
      if (solver.info() != Eigen::Success) throw Error("non-rigid registration: the system could not be factorised");
      const Eigen::MatrixXd next = solver.solve(rhs);
      const double change = (next - x).norm() / std::max(1.0, x.norm());
      x = next;
      update_current();
      result.pairs = pairs;
      if (change < 1e-4) break;
    }
  result.vertices = current;
  return result;
}

}  // namespace codetalker::geometry
