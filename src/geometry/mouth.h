// The mouth of a head mesh: its lip line (the border of the mouth opening, split at the
// corners into the upper and the lower lip's side), which vertices belong to which lip, and
// the cut that opens a mouth whose lips are one sheet (many scans).
//
// Lip sides are decided by the mesh's own connectivity: a vertex belongs to the lip whose
// side of the lip line is nearer along the surface (Dijkstra over the edges), and a mouth
// opening separates the lips, so the inner edge of the upper lip is near the upper lip's
// side even where the lower lip is closer in space.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <vector>

#include "geometry/surface.h"

namespace codetalker::geometry {

// The vertices joined to each vertex by an edge (sorted).
std::vector<std::vector<int>> adjacency(const std::vector<int32_t>& triangles, size_t num_vertices);
// Distance along the edges from the nearest seed, up to `radius` (beyond: infinity), and
// that seed (-1 beyond) when nearest_seed is given.
std::vector<double> distances_from(const Points& vertices, const std::vector<std::vector<int>>& adjacency,
                                   const std::vector<int>& seeds, double radius, std::vector<int>* nearest_seed = nullptr);

// Every open border of a triangle mesh as a closed loop of vertices in order.
std::vector<std::vector<int>> boundary_loops(const std::vector<int32_t>& triangles, size_t num_vertices);

struct LipLine {
  std::vector<int> upper, lower;  // vertices along the upper / lower lip's border, corner to corner (same order)
  int left = -1, right = -1;      // the corners (first and last of both lists)
  bool found() const { return left >= 0; }
  // The point at fraction s of one lip's border (by length, from `left`), and the border
  // vertex nearest it; v: the positions (of any pose of the mesh).
  Eigen::Vector3d at(const Points& v, bool upper_lip, double s) const;
  int vertex_at(const Points& v, bool upper_lip, double s) const;
};

// A closed loop of vertices split at its extremes along `across` into the half that lies
// higher along `up` (upper) and the other, both ordered from the `across`-lowest corner.
LipLine split_loop(const std::vector<int>& loop, const Points& vertices, const Eigen::Vector3d& across, const Eigen::Vector3d& up);

// The mouth opening of a template in the datasets' frame (y up, facing +z): the open
// border that lies in front, centred across x, and is wider than 10 % of the head; split
// at its extreme vertices along x. Not found when no border qualifies (joined lips).
LipLine find_template_mouth(const Points& vertices, const std::vector<int32_t>& triangles);

// Lip side of a vertex: kUpper / kLower within `radius` (surface distance) of the lip line
// and on one side of it, kEither elsewhere (the corners, far from the mouth).
enum LipSide : int8_t { kEither = 0, kUpper = 1, kLower = 2 };
// Sides from seeds: vertices of `upper` are kUpper, of `lower` kLower (a vertex in both,
// a corner, is neither); every vertex within `radius` of a seed along the surface takes
// the side of the nearer, unless the two are within `tie` of each other (kEither).
std::vector<LipSide> lip_sides_from(const Points& vertices, const std::vector<int32_t>& triangles,
                                    const std::vector<int>& upper, const std::vector<int>& lower, double radius, double tie);

// A polyline through points (the fitted source's lip line in the target's frame).
struct Polyline {
  Points points;
  // Closest point, its distance and its parameter in [0, 1] along the line's length.
  double distance(const Eigen::Vector3d& p, double* t = nullptr, Eigen::Vector3d* closest = nullptr) const;
};

// Whether the target's lips are joined along `line` (its middle 60 %): triangles within
// `near` of it that reach above and below it (along `up`) by more than `near` / 4.
bool lips_joined(const Surface& target, const Polyline& line, const Eigen::Vector3d& up, double near);

// The mouth seam cut: a path over the target's edges from the vertex nearest one end of
// `line` to the one nearest the other, kept close to it; its inner vertices are doubled,
// the triangles below the path (along `up`) moved onto the copies. Appends the copies to
// `vertices` (each a copy of the vertex `copies[k]`) and rewrites `triangles`; returns the
// path (corner to corner), empty when no path was found.
std::vector<int> cut_along(Points& vertices, std::vector<int32_t>& triangles, const Polyline& line,
                           const Eigen::Vector3d& up, double near, std::vector<int32_t>* copies);

}  // namespace codetalker::geometry
