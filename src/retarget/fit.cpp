// retarget::fit: similarity alignment, non-rigid registration, then one correspondence
// per target vertex (src/geometry does the geometry; this file decides what to keep).
#include <xxhash.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "codetalker/io/error.h"
#include "codetalker/retarget.h"
#include "geometry/align.h"
#include "geometry/nonrigid.h"

namespace codetalker::retarget {

namespace {

using geometry::Points;

// Target vertices this close to the fitted source move fully; beyond kFarEnd not at all
// (fractions of the target's bounding-box diagonal), smoothly in between.
constexpr double kNearEnd = 0.015, kFarEnd = 0.05;
// A head fits a head: after the similarity alignment its trimmed residual stays small, and
// the registration leaves the face close. Beyond these (% of the diagonal) it is no head.
constexpr double kMaxAlignmentResidual = 3.0, kMaxFaceP95 = 2.5;

double smooth_falloff(double d) {
  if (d <= kNearEnd) return 1;
  if (d >= kFarEnd) return 0;
  const double x = (d - kNearEnd) / (kFarEnd - kNearEnd);
  return 1 - x * x * (3 - 2 * x);
}

Residuals stats(std::vector<double> d, double diag) {
  Residuals r;
  r.vertices = static_cast<int64_t>(d.size());
  if (d.empty()) return r;
  std::sort(d.begin(), d.end());
  double s = 0;
  for (double v : d) s += v;
  r.mean = 100 * s / static_cast<double>(d.size()) / diag;
  r.p95 = 100 * d[std::min(d.size() - 1, static_cast<size_t>(0.95 * static_cast<double>(d.size())))] / diag;
  r.max = 100 * d.back() / diag;
  return r;
}

void check_mesh(const io::Mesh& m, const std::string& name) {
  if (m.num_vertices() < 4) throw FormatError(name, "the mesh has fewer than 4 vertices");
  if (m.num_faces() < 1) throw FormatError(name, "the mesh has no faces");
  for (float v : m.vertices)
    if (!std::isfinite(v)) throw FormatError(name, "a vertex coordinate is not finite (NaN or infinity)");
  for (int32_t f : m.faces)
    if (f < 0 || f >= m.num_vertices()) throw FormatError(name, "a face index is out of range");
}

Eigen::Vector3d landmark_point(int64_t vertex, const double* point, const Points& vertices) {
  return vertex >= 0 ? vertices[static_cast<size_t>(vertex)] : Eigen::Vector3d(point[0], point[1], point[2]);
}

}  // namespace

MeshIdentity identity_of(const io::Mesh& mesh) {
  XXH3_state_t* state = XXH3_createState();
  XXH3_64bits_reset(state);
  XXH3_64bits_update(state, mesh.vertices.data(), mesh.vertices.size() * sizeof(float));
  XXH3_64bits_update(state, mesh.faces.data(), mesh.faces.size() * sizeof(int32_t));
  const XXH64_hash_t h = XXH3_64bits_digest(state);
  XXH3_freeState(state);
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return {mesh.num_vertices(), hex};
}

Fit fit(const io::Mesh& source, const std::string& source_name, const io::Mesh& target,
        const std::string& target_name, const std::string& target_mesh, const FitOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  check_mesh(source, source_name);
  check_mesh(target, target_name);
  const Points sp = geometry::to_points(source.vertices), tp = geometry::to_points(target.vertices);
  const geometry::Surface src(sp, source.faces), tgt(tp, target.faces);
  const double diag = tgt.diagonal();
  if (!(diag > 0)) throw FormatError(target_name, "the mesh has no extent (all vertices coincide)");

  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> pairs;
  for (const auto& l : options.landmarks)
    pairs.emplace_back(landmark_point(l.source_vertex, l.source_point, sp), landmark_point(l.target_vertex, l.target_point, tp));
  const geometry::AlignResult al = geometry::align_similarity(src, tgt, pairs);

  Points aligned(sp.size());
  for (size_t i = 0; i < sp.size(); ++i) aligned[i] = al.transform.apply(sp[i]);
  std::vector<std::pair<int, Eigen::Vector3d>> nonrigid_landmarks;
  for (size_t k = 0; k < pairs.size(); ++k) {
    const auto& l = options.landmarks[k];
    const int v = l.source_vertex >= 0 ? static_cast<int>(l.source_vertex) : src.nearest_vertex(pairs[k].first);
    nonrigid_landmarks.emplace_back(v, pairs[k].second);
  }
  const geometry::NonrigidResult nr = geometry::nonrigid_icp(aligned, source.faces, tgt, geometry::NonrigidOptions{},
                                                             nonrigid_landmarks);
  const geometry::Surface fitted(nr.vertices, source.faces);

  // The source's face: its front half (the template faces +z).
  double zmin = sp[0].z(), zmax = zmin;
  for (const auto& p : sp) zmin = std::min(zmin, p.z()), zmax = std::max(zmax, p.z());
  const double zmid = 0.5 * (zmin + zmax);

  Fit f;
  f.source = identity_of(source);
  f.target = identity_of(target);
  f.source_name = source_name, f.target_name = target_name, f.target_mesh = target_mesh;
  f.source_rest = source.vertices;
  f.target_rest = target.vertices;
  f.target_triangles = target.faces;
  f.scale = al.transform.scale;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) f.rotation[r * 3 + c] = al.transform.rotation(r, c);
  const size_t nt = tp.size();
  f.corner.resize(nt * 3), f.bary.resize(nt * 3), f.offset.resize(nt), f.weight.resize(nt);
  std::vector<double> all, face;
  int64_t moving = 0;
  for (size_t j = 0; j < nt; ++j) {
    const geometry::SurfacePoint c = fitted.closest(tp[j]);
    const int32_t* tri = &source.faces[static_cast<size_t>(c.triangle) * 3];
    double z = 0;
    for (int k = 0; k < 3; ++k) {
      f.corner[3 * j + static_cast<size_t>(k)] = tri[k];
      f.bary[3 * j + static_cast<size_t>(k)] = static_cast<float>(c.bary[static_cast<size_t>(k)]);
      z += c.bary[static_cast<size_t>(k)] * sp[static_cast<size_t>(tri[k])].z();
    }
    f.offset[j] = static_cast<float>((tp[j] - c.point).dot(fitted.normal_at(c)));
    f.weight[j] = static_cast<float>(smooth_falloff(c.distance / diag));
    moving += f.weight[j] > 0;
    all.push_back(c.distance);
    if (z > zmid && f.weight[j] > 0) face.push_back(c.distance);
  }

  FitReport& r = f.report;
  r.overall = stats(all, diag);
  r.face = stats(face, diag);
  r.alignment_residual = 100 * al.residual / diag;
  r.scale = f.scale;
  std::copy(f.rotation, f.rotation + 9, r.rotation);
  for (int k = 0; k < 3; ++k) r.translation[k] = f.translation[k] = al.transform.translation[k];
  f.fitted_source = geometry::to_floats(nr.vertices);
  f.source_triangles = source.faces;
  r.target_diagonal = diag;
  r.moving_vertices = moving;
  if (!nonrigid_landmarks.empty()) {
    double e = 0;
    for (const auto& [v, p] : nonrigid_landmarks) e += (nr.vertices[static_cast<size_t>(v)] - p).norm();
    r.landmark_error = 100 * e / static_cast<double>(nonrigid_landmarks.size()) / diag;
  }
  char why[256];
  r.head_like = r.alignment_residual <= kMaxAlignmentResidual && r.face.p95 <= kMaxFaceP95 &&
                r.face.vertices >= std::min<int64_t>(100, static_cast<int64_t>(nt) / 4);
  std::snprintf(why, sizeof why, "similarity residual %.2f %% (head <= %.1f %%), face p95 %.2f %% (head <= %.1f %%), %lld face vertices",
                r.alignment_residual, kMaxAlignmentResidual, r.face.p95, kMaxFaceP95, static_cast<long long>(r.face.vertices));
  r.verdict = why;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!r.head_like && !options.force)
    throw FormatError(target_name, std::string("does not look like a head: ") + why + " (--force keeps the fit)");
  return f;
}

}  // namespace codetalker::retarget
