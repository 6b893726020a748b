// Closest points on a triangle surface: a k-d tree over the vertices, refined on the
// triangles around the nearest ones (exact for the meshes registration sees: the closest
// point of a surface lies on a triangle of one of its vertices' nearest neighbours).
#pragma once

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <vector>

namespace codetalker::geometry {

using Points = std::vector<Eigen::Vector3d>;

// A k-d tree over points (median splits, leaves of up to 8).
class KdTree {
 public:
  KdTree() = default;
  explicit KdTree(const Points& points);
  // Over the points `subset` names only (indices into `points`).
  KdTree(const Points& points, std::vector<int> subset);
  // Index of the nearest point (-1 when empty) and its squared distance.
  int nearest(const Eigen::Vector3d& q, double* dist2 = nullptr) const;
  // The k nearest (ascending distance).
  std::vector<int> k_nearest(const Eigen::Vector3d& q, int k) const;

 private:
  struct Node { int begin, end, left = -1, right = -1, axis = -1; double split = 0; };
  int build(int begin, int end, int depth);
  void search(int node, const Eigen::Vector3d& q, int k, std::vector<std::pair<double, int>>& best) const;
  const Points* points_ = nullptr;
  std::vector<int> order_;
  std::vector<Node> nodes_;
};

struct SurfacePoint {
  int triangle = -1;
  std::array<double, 3> bary{};  // weights of the triangle's three vertices
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  double distance = 0;
  bool on_boundary = false;      // nearest vertex lies on an open border of the surface
};

// A triangle mesh ready for closest-point queries.
class Surface {
 public:
  Surface(Points vertices, std::vector<int32_t> triangles);
  const Points& vertices() const { return vertices_; }
  const std::vector<int32_t>& triangles() const { return triangles_; }
  const Points& normals() const { return normals_; }   // area-weighted vertex normals, unit
  const std::vector<bool>& boundary() const { return boundary_; }
  double diagonal() const { return diagonal_; }        // of the bounding box
  SurfacePoint closest(const Eigen::Vector3d& q) const;
  // Every triangle whose closest point lies within `slack` of the closest one's, nearest
  // first (more than one where sheets touch: lips that meet, eyelids).
  std::vector<SurfacePoint> closest_candidates(const Eigen::Vector3d& q, double slack) const;
  // The nearest vertex that belongs to a triangle.
  int nearest_vertex(const Eigen::Vector3d& q) const { return tree_.nearest(q); }
  // The normal interpolated at a surface point (unit).
  Eigen::Vector3d normal_at(const SurfacePoint& p) const;

 private:
  SurfacePoint on_triangle(const Eigen::Vector3d& q, int triangle) const;
  Points vertices_;
  std::vector<int32_t> triangles_;
  Points normals_;
  std::vector<bool> boundary_;
  std::vector<std::vector<int>> vertex_triangles_;
  KdTree tree_;
  double diagonal_ = 0;
};

// The closest point of triangle (a, b, c) to p, with its barycentric weights.
Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& c, std::array<double, 3>* bary);

// Area-weighted unit vertex normals.
Points vertex_normals(const Points& vertices, const std::vector<int32_t>& triangles);

// Points from a V*3 float array, and back.
Points to_points(const std::vector<float>& xyz);
std::vector<float> to_floats(const Points& points);

}  // namespace codetalker::geometry
