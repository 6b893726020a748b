// retarget::fit: similarity alignment, non-rigid registration, then one correspondence
// per target vertex (src/geometry does the geometry; this file decides what to keep).
#include <xxhash.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "codetalker/io/error.h"
#include "codetalker/retarget.h"
#include "codetalker/retarget/scene_motion.h"
#include "geometry/align.h"
#include "geometry/nonrigid.h"
#include "retarget/fit_mouth.h"
#include "retarget/fit_region.h"

namespace codetalker::retarget {

namespace {

using geometry::Points;

// Target vertices this close to the fitted source move fully; beyond kFarEnd not at all
// (fractions of the target's bounding-box diagonal), smoothly in between.
constexpr double kNearEnd = 0.015, kFarEnd = 0.05;
// A head fits a head: after the similarity alignment its trimmed residual stays small, the
// registration leaves the face close (% of the diagonal), and the source's face covers a
// good part of the target (a sphere, a cube or a cloud meets the face only in a patch).
// The registration may bend the source's face only so far (mean, % of the diagonal): onto
// a sphere or a cube it fits closely, but bent out of shape.
// A target vertex on one lip's side takes the nearest point off the other lip unless that
// is this much farther (fraction of the diagonal) than the nearest point: its side was misjudged.
constexpr double kSideSlack = 0.02;
// ... and takes the source's skin on its side over a nearer point of another source piece
// (its mouth cavity) unless that is this much nearer: a lip curling deep into the mouth
// (FLAME's inner lips) stays with the cavity.
constexpr double kSkinSlack = 0.005;
// A similarity this close (trimmed mean distance, fraction of the diagonal) is taken as is.
constexpr double kExactAlignment = 0.002;
// A head found in a part of a larger mesh: the registration moved the template's nose tip at
// most this far (% of the part's diagonal; modelled heads 0.9-1.4, a tube's end 6.6, a face
// fitted onto a torso 5.9). A whole elongated mesh beyond it is looked into too (not every
// head: BIWI.ply's scan, not elongated, has a long nose, 6.8).
constexpr double kMaxPartNoseDeformation = 3.0;
constexpr double kMaxAlignmentResidual = 4.0, kMaxFaceMean = 1.5, kMinFaceFraction = 0.35, kMaxDeformation = 5.0;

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

Points transformed(const Points& p, const geometry::Similarity& s) {
  Points out(p.size());
  for (size_t i = 0; i < p.size(); ++i) out[i] = s.apply(p[i]);
  return out;
}

// `r`, an alignment onto the target turned back by `turn` (target = turn * turned), as the
// same alignment onto the target itself.
geometry::AlignResult turned_forward(geometry::AlignResult r, const Eigen::Matrix3d& turn) {
  r.transform.rotation = turn * r.transform.rotation;
  r.transform.translation = turn * r.transform.translation;
  return r;
}

geometry::Surface turned_back(const geometry::Surface& tgt, const Eigen::Matrix3d& turn) {
  Points back(tgt.vertices().size());
  for (size_t i = 0; i < back.size(); ++i) back[i] = turn.transpose() * tgt.vertices()[i];
  return geometry::Surface(std::move(back), tgt.triangles());
}

// The rotation among the 24 that only permute and flip axes nearest to `r` (the
// orientation a DCC tool's export gives a head: z up, facing -z or +x, ...) and its angle from r.
Eigen::Matrix3d nearest_axis_rotation(const Eigen::Matrix3d& r, double* angle) {
  static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  Eigen::Matrix3d best = Eigen::Matrix3d::Identity();
  double best_trace = -1e300;
  for (const auto& perm : perms)
    for (int signs = 0; signs < 8; ++signs) {
      Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
      for (int k = 0; k < 3; ++k) a(perm[k], k) = (signs >> k) & 1 ? -1 : 1;
      if (a.determinant() < 0) continue;
      const double trace = (a.transpose() * r).trace();
      if (trace > best_trace) best_trace = trace, best = a;
    }
  *angle = std::acos(std::clamp((best_trace - 1) / 2, -1.0, 1.0));
  return best;
}

// A head far from every axis-aligned orientation: the conventional alignment (its nose-tip
// start and long two-way refinement) of the target turned back by the winning candidate's
// rotation, then once more by that result's finer one, turned forward again. The candidate
// stays when no result lies within 30 degrees of it.
geometry::AlignResult refined_in_turned_frame(const geometry::Surface& src, const geometry::Surface& tgt,
                                              const geometry::AlignResult& candidate) {
  const auto conventional_turned_by = [&](const Eigen::Matrix3d& turn, geometry::AlignResult* out) {
    const geometry::Surface turned = turned_back(tgt, turn);
    bool found = false;
    for (int axis : {1, 0}) {
      const geometry::AlignResult r = turned_forward(geometry::align_conventional(src, turned, axis), turn);
      const double cos_angle = ((candidate.transform.rotation.transpose() * r.transform.rotation).trace() - 1) / 2;
      if (cos_angle > std::cos(30 * M_PI / 180) && (!found || r.residual < out->residual)) *out = r, found = true;
    }
    return found;
  };
  geometry::AlignResult first, second;
  if (!conventional_turned_by(candidate.transform.rotation, &first)) return candidate;
  if (conventional_turned_by(first.transform.rotation, &second) && second.residual < first.residual) return second;
  return first;
}

// The alignment's candidates checked by a quick, stiff registration each: the one whose
// face then lies closest to the target (and the target to it) wins. A head's outline alone
// can fit upside down or turned; its registered face cannot.
//
// A head that wins in another orientation is then fitted as if it were upright: turned back
// exactly (axes permuted and flipped, so an export with z up or facing -z is the very mesh
// upright) and checked again, so it aligns as precisely as the upright head would; the
// candidates' own refinement is coarser (a 6-degree miss sends the lips' line astray).
geometry::AlignResult checked_alignment(const geometry::Surface& src, const geometry::Surface& tgt, bool turned = false) {
  // First the conventional orientation (glTF's and the datasets': y up, facing +z), then
  // the principal-axes candidates; another orientation must fit clearly better to win.
  std::vector<geometry::AlignResult> candidates = {geometry::align_conventional(src, tgt, 1),
                                                   geometry::align_conventional(src, tgt, 0)};
  const size_t conventional = candidates.size();
  const double diag = tgt.diagonal(), cap = 0.05 * diag;
  // A conventional candidate that fits all but exactly (a template onto its own mesh, or a
  // scan of the same head) needs no check: a head upside down or turned cannot fit so close.
  const auto closer = [](const geometry::AlignResult& a, const geometry::AlignResult& b) { return a.residual < b.residual; };
  const geometry::AlignResult& nearest = *std::min_element(candidates.begin(), candidates.end(), closer);
  if (nearest.residual <= kExactAlignment * diag) return nearest;
  for (const auto& c : geometry::align_candidates(src, tgt, 3)) candidates.push_back(c);
  double zmin = 1e300, zmax = -1e300;
  for (const auto& p : src.vertices()) zmin = std::min(zmin, p.z()), zmax = std::max(zmax, p.z());
  geometry::NonrigidOptions quick;
  quick.stiffness = {20, 5};
  quick.iterations = 1;
  size_t best = 0;
  double best_cost = 1e300;
  for (size_t c = 0; c < candidates.size(); ++c) {
    const Points aligned = transformed(src.vertices(), candidates[c].transform);
    const geometry::Surface fitted(geometry::nonrigid_icp(aligned, src.triangles(), tgt, quick).vertices, src.triangles());
    double a = 0, b = 0, bend = 0;
    int na = 0, nb = 0;
    const size_t ts = std::max<size_t>(1, tgt.vertices().size() / 1500), ss = std::max<size_t>(1, src.vertices().size() / 1500);
    for (size_t j = 0; j < tgt.vertices().size(); j += ts) a += std::min(cap, fitted.closest(tgt.vertices()[j]).distance), ++na;
    for (size_t i = 0; i < src.vertices().size(); i += ss)
      if (src.vertices()[i].z() > 0.5 * (zmin + zmax))  // the source's face must find the target
        b += std::min(cap, tgt.closest(fitted.vertices()[i]).distance), bend += (fitted.vertices()[i] - aligned[i]).norm(), ++nb;
    // How far the face had to bend to get there counts too: pressed onto the back of a head
    // it fits as closely, but only with its nose and lips flattened.
    const double cost = a / std::max(1, na) + b / std::max(1, nb) + bend / std::max(1, nb);
    if (c == 0 || (c < conventional ? cost < best_cost : cost < 0.8 * best_cost)) best_cost = cost, best = c;
  }
  if (best < conventional || turned) return candidates[best];
  double angle = 0;
  const Eigen::Matrix3d axes = nearest_axis_rotation(candidates[best].transform.rotation, &angle);
  if (angle > 30 * M_PI / 180) return refined_in_turned_frame(src, tgt, candidates[best]);
  return turned_forward(checked_alignment(src, turned_back(tgt, axes), true), axes);
}

// The fitted source restricted to one lip's side: the triangles with no vertex on the
// other lip (their indices into the source's triangles in `index`).
struct SideSurface {
  geometry::Surface surface;
  std::vector<int> index;
};
SideSurface side_surface(const geometry::Surface& fitted, const std::vector<geometry::LipSide>& side, geometry::LipSide other,
                         const std::vector<bool>& skin) {
  std::vector<int32_t> tris;
  std::vector<int> index;
  const auto& all = fitted.triangles();
  for (size_t t = 0; t + 2 < all.size(); t += 3) {
    if (side[static_cast<size_t>(all[t])] == other || side[static_cast<size_t>(all[t + 1])] == other ||
        side[static_cast<size_t>(all[t + 2])] == other || !skin[static_cast<size_t>(all[t])])
      continue;
    tris.insert(tris.end(), {all[t], all[t + 1], all[t + 2]});
    index.push_back(static_cast<int>(t / 3));
  }
  return {geometry::Surface(fitted.vertices(), std::move(tris)), std::move(index)};
}

// Per vertex: whether it lies in the mesh's largest connected piece (coincident vertices welded).
std::vector<bool> in_largest_piece(const std::vector<float>& positions, const std::vector<int32_t>& triangles) {
  int32_t count = 0;
  const std::vector<int32_t> piece = connected_pieces(positions, triangles, &count);
  const int32_t largest = largest_piece(piece, count);
  std::vector<bool> out(piece.size());
  for (size_t v = 0; v < piece.size(); ++v) out[v] = piece[v] == largest;
  return out;
}

// The fitted source point of every target vertex. A target vertex on one lip's side (near
// the mouth, fit_mouth.cpp) looks only at the source's triangles off the other lip: where
// the lips nearly meet, the other lip may be nearer in space. Where source sheets touch
// (lips that meet at rest, closed eyelids) a target vertex is as close to one as to the
// other: its target neighbours vote for the sheet (the candidate whose corners are, or
// neighbour, the corners of most neighbours' choices), twice over so votes spread along a seam.
std::vector<geometry::SurfacePoint> correspondences(const geometry::Surface& fitted, const io::Mesh& source,
                                                    const MouthFit& mouth, double diag) {
  const size_t nt = mouth.target.size();
  std::vector<std::vector<geometry::SurfacePoint>> cand(nt);
  std::vector<size_t> pick(nt, 0);
  // The skins: each mesh's largest piece. A lip's vertex on the target's skin takes none of
  // the source's other pieces (a mouth cavity behind the lips, which stands still): FLAME's
  // lower lip turned 20 degrees took the bundled head's cavity, and stood still while the
  // mouth opened. (A target's own cavity may take the source's.)
  const std::vector<bool> source_skin = in_largest_piece(source.vertices, source.faces),
                          target_skin = in_largest_piece(geometry::to_floats(mouth.target), mouth.target_triangles);
  const std::vector<bool> anywhere(source_skin.size(), true);
  const SideSurface upper = side_surface(fitted, mouth.source_side, geometry::kLower, anywhere),
                    lower = side_surface(fitted, mouth.source_side, geometry::kUpper, anywhere),
                    upper_skin = side_surface(fitted, mouth.source_side, geometry::kLower, source_skin),
                    lower_skin = side_surface(fitted, mouth.source_side, geometry::kUpper, source_skin);
  for (size_t j = 0; j < nt; ++j) {
    const Eigen::Vector3d& q = mouth.target[j];
    cand[j] = fitted.closest_candidates(q, 5e-3 * diag);
    const geometry::LipSide side = mouth.target_side[j];
    if (side == geometry::kEither) continue;
    const SideSurface* own = side == geometry::kUpper ? &upper : &lower;
    std::vector<geometry::SurfacePoint> c = own->surface.closest_candidates(q, 5e-3 * diag);
    if (target_skin[j]) {  // the skin of its lip when that is nearly as near
      const SideSurface* skin = side == geometry::kUpper ? &upper_skin : &lower_skin;
      std::vector<geometry::SurfacePoint> s = skin->surface.closest_candidates(q, 5e-3 * diag);
      if (!s.empty() && (c.empty() || s[0].distance <= c[0].distance + kSkinSlack * diag)) own = skin, c = std::move(s);
    }
    if (c.empty() || c[0].distance > cand[j][0].distance + kSideSlack * diag) continue;
    for (auto& p : c) p.triangle = own->index[static_cast<size_t>(p.triangle)];
    cand[j] = std::move(c);
  }
  const auto source_ring = io::vertex_neighbours(source.faces, source.num_vertices());
  const auto target_ring = io::vertex_neighbours(mouth.target_triangles, static_cast<int64_t>(nt));
  auto touches = [&](int t, int u) {  // a corner of triangle t is, or neighbours, a corner of u
    for (int a = 0; a < 3; ++a) {
      const int32_t va = source.faces[static_cast<size_t>(t) * 3 + a];
      const auto& ring = source_ring[static_cast<size_t>(va)];
      for (int b = 0; b < 3; ++b) {
        const int32_t vb = source.faces[static_cast<size_t>(u) * 3 + b];
        if (va == vb || std::binary_search(ring.begin(), ring.end(), vb)) return true;
      }
    }
    return false;
  };
  for (int pass = 0; pass < 2; ++pass)
    for (size_t j = 0; j < nt; ++j) {
      if (cand[j].size() < 2) continue;
      int best_score = -1;
      for (size_t c = 0; c < cand[j].size(); ++c) {
        int score = 0;
        for (int32_t n : target_ring[j])
          score += touches(cand[j][c].triangle, cand[static_cast<size_t>(n)][pick[static_cast<size_t>(n)]].triangle);
        if (score > best_score) best_score = score, pick[j] = c;
      }
    }
  std::vector<geometry::SurfacePoint> out(nt);
  for (size_t j = 0; j < nt; ++j) out[j] = cand[j][pick[j]];
  return out;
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

namespace {

// The source's eye openings: its open borders in front (z above zmid) and above the lip line
// (by more than half the mouth's width), with the vertices next to them.
std::vector<int> eye_borders(const Points& sp, const std::vector<int32_t>& faces, const geometry::LipLine& lips, double zmid) {
  const Eigen::Vector3d& left = sp[static_cast<size_t>(lips.left)], &right = sp[static_cast<size_t>(lips.right)];
  const double lip_y = 0.5 * (left.y() + right.y()), width = (left - right).norm();
  const auto adjacent = geometry::adjacency(faces, sp.size());
  std::vector<char> taken(sp.size(), 0);
  for (const auto& loop : geometry::boundary_loops(faces, sp.size())) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int i : loop) c += sp[static_cast<size_t>(i)];
    c /= static_cast<double>(loop.size());
    if (c.z() <= zmid || c.y() < lip_y + 0.5 * width || std::find(loop.begin(), loop.end(), lips.left) != loop.end()) continue;
    for (int i : loop) {
      taken[static_cast<size_t>(i)] = 1;
      for (int j : adjacent[static_cast<size_t>(i)]) taken[static_cast<size_t>(j)] = 1;
    }
  }
  std::vector<int> out;
  for (size_t i = 0; i < taken.size(); ++i)
    if (taken[i]) out.push_back(static_cast<int>(i));
  return out;
}

// The fit of the whole target as it is, taken for a head or not (report.head_like).
Fit fit_mesh(const io::Mesh& source, const std::string& source_name, const io::Mesh& target,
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
  const geometry::AlignResult al = pairs.empty() ? checked_alignment(src, tgt) : geometry::align_similarity(src, tgt, pairs);
  const auto aligned_at = std::chrono::steady_clock::now();

  const Points aligned = transformed(sp, al.transform);
  std::vector<std::pair<int, Eigen::Vector3d>> nonrigid_landmarks;
  for (size_t k = 0; k < pairs.size(); ++k) {
    const auto& l = options.landmarks[k];
    const int v = l.source_vertex >= 0 ? static_cast<int>(l.source_vertex) : src.nearest_vertex(pairs[k].first);
    nonrigid_landmarks.emplace_back(v, pairs[k].second);
  }
  geometry::NonrigidResult nr = geometry::nonrigid_icp(aligned, source.faces, tgt, geometry::NonrigidOptions{}, nonrigid_landmarks);

  // The source's face: its front half (the template faces +z).
  double zmin = sp[0].z(), zmax = zmin;
  for (const auto& p : sp) zmin = std::min(zmin, p.z()), zmax = std::max(zmax, p.z());
  const double zmid = 0.5 * (zmin + zmax);

  Fit f;
  f.source = identity_of(source);
  f.target = identity_of(target);
  f.source_name = source_name, f.target_name = target_name, f.target_mesh = target_mesh;
  f.source_rest = source.vertices;
  f.scale = al.transform.scale;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) f.rotation[r * 3 + c] = al.transform.rotation(r, c);
  // The mouth: the source's lip line, the target's opening near the fitted one, lip sides,
  // and joined lips cut (the target written is then the cut mesh).
  const geometry::LipLine source_lips = geometry::find_template_mouth(sp, source.faces);
  auto mouth_of = [&] {
    const geometry::LipLine target_lips =
        find_target_mouth(source_lips, nr.vertices, tgt, al.transform.rotation.col(1), al.transform.rotation.col(0));
    return fit_mouth(sp, source.faces, source_lips, nr.vertices, tgt, target_lips, al.transform.rotation.col(1), options.cut);
  };
  MouthFit mouth = mouth_of();
  Points judged;  // the registration the verdict's "face bent" measures (empty: the final one)
  if (mouth.report.cut) {
    // Joined lips protrude where the source has its mouth cavity (a sheet behind its lips,
    // facing backwards), which the registration presses onto them unless the normals' sign
    // counts: registered again so, the cavity stays inside and the lips meet the lips.
    geometry::NonrigidOptions facing;
    facing.signed_normals = true;
    nr = geometry::nonrigid_icp(aligned, source.faces, tgt, facing, nonrigid_landmarks);
    // Without the user's landmarks, the lips' junction found on the target holds the
    // source's lips (the registration may leave them at the base of the nose), and its eye
    // openings stay where they were registered (pulling the mouth alone drags them down the
    // face, and blinks with them). That pull is a correction this
    // head asked for, not a non-head bent into a face: "face bent" is judged without it.
    auto landmarks = nonrigid_landmarks;
    if (landmarks.empty())
      landmarks = lip_junction_landmarks(source_lips, sp, nr.vertices, tgt, al.transform.rotation.col(1),
                                         al.transform.rotation.col(2));
    if (landmarks.size() > nonrigid_landmarks.size()) {
      judged = nr.vertices;
      for (int i : eye_borders(sp, source.faces, source_lips, zmid)) landmarks.emplace_back(i, nr.vertices[static_cast<size_t>(i)]);
      nr = geometry::nonrigid_icp(aligned, source.faces, tgt, facing, landmarks);
    }
    mouth = mouth_of();
  }
  const geometry::Surface fitted(nr.vertices, source.faces);
  const auto registered_at = std::chrono::steady_clock::now();
  f.target_rest = geometry::to_floats(mouth.target);
  std::copy(target.vertices.begin(), target.vertices.end(), f.target_rest.begin());  // bit-exact originals
  f.target_triangles = mouth.target_triangles;
  f.cut_copies = mouth.copies;
  f.report.mouth = mouth.report;
  const Points& tp_out = mouth.target;
  const size_t nt = tp_out.size();
  f.corner.resize(nt * 3), f.bary.resize(nt * 3), f.offset.resize(nt), f.weight.resize(nt);
  const std::vector<geometry::SurfacePoint> chosen = correspondences(fitted, source, mouth, diag);
  std::vector<double> all, face;
  int64_t moving = 0;
  for (size_t j = 0; j < nt; ++j) {
    const geometry::SurfacePoint& c = chosen[j];
    const int32_t* tri = &source.faces[static_cast<size_t>(c.triangle) * 3];
    double z = 0;
    for (int k = 0; k < 3; ++k) {
      f.corner[3 * j + static_cast<size_t>(k)] = tri[k];
      f.bary[3 * j + static_cast<size_t>(k)] = static_cast<float>(c.bary[static_cast<size_t>(k)]);
      z += c.bary[static_cast<size_t>(k)] * sp[static_cast<size_t>(tri[k])].z();
    }
    f.offset[j] = static_cast<float>((tp_out[j] - c.point).dot(fitted.normal_at(c)));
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
  char why[512];
  {  // how far the registration had to bend the source's face (its front half)
    double bend = 0;
    int n = 0;
    const Points& registered = judged.empty() ? nr.vertices : judged;
    for (size_t i = 0; i < sp.size(); ++i)
      if (sp[i].z() > zmid) bend += (registered[i] - aligned[i]).norm(), ++n;
    r.deformation = 100 * bend / std::max(1, n) / diag;
    size_t nose = 0;  // the template's front-most vertex
    for (size_t i = 0; i < sp.size(); ++i)
      if (sp[i].z() > sp[nose].z()) nose = i;
    r.nose_deformation = 100 * (registered[nose] - aligned[nose]).norm() / diag;
  }
  const double fraction = static_cast<double>(r.face.vertices) / static_cast<double>(nt);
  r.head_like = r.alignment_residual <= kMaxAlignmentResidual && r.face.mean <= kMaxFaceMean &&
                fraction >= kMinFaceFraction && r.deformation <= kMaxDeformation;
  std::snprintf(why, sizeof why,
                "similarity residual %.2f %% (a head: <= %.1f %%), face residual mean %.2f %% (<= %.1f %%), "
                "face covers %.0f %% of the target (>= %.0f %%), face bent %.2f %% (<= %.1f %%)",
                r.alignment_residual, kMaxAlignmentResidual, r.face.mean, kMaxFaceMean, 100 * fraction,
                100 * kMinFaceFraction, r.deformation, kMaxDeformation);
  r.verdict = why;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  r.align_seconds = std::chrono::duration<double>(aligned_at - start).count();
  r.register_seconds = std::chrono::duration<double>(registered_at - aligned_at).count();
  return f;
}

}  // namespace

Fit fit(const io::Mesh& source, const std::string& source_name, const io::Mesh& target,
        const std::string& target_name, const std::string& target_mesh, const FitOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  Fit whole = fit_mesh(source, source_name, target, target_name, target_mesh, options);
  std::string also;
  if (options.landmarks.empty() && may_hold_a_head(target) &&
      (!whole.report.head_like || whole.report.nose_deformation > kMaxPartNoseDeformation)) {
    // An elongated mesh (a character's whole body): not a head as a whole, or taken for one
    // with the template's nose pressed flat (the face fitted onto a torso). Its head is
    // looked for in either end, the first part taken for a head with its nose kept.
    const std::vector<MeshRegion> regions = head_regions(target);
    if (!options.quiet)
      std::fprintf(stderr, "%s: %s as a whole (%s; the nose moved %.1f %%); looking for one in either end of it...\n",
                   target_name.c_str(), whole.report.head_like ? "a doubtful head" : "not a head",
                   whole.report.verdict.c_str(), whole.report.nose_deformation);
    for (const MeshRegion& region : regions) {
      if (!options.quiet) std::fprintf(stderr, "  %s\n", region.description.c_str());
      Fit part;
      try {
        part = fit_mesh(source, source_name, region.mesh, target_name, target_mesh, options);
      } catch (const Error&) {
        continue;  // a part the fit cannot take (no extent, no triangles)
      }
      // A part passes the head check more easily than a whole mesh (a tube's end is round
      // and face-sized): its nose must keep its shape too.
      if (!part.report.head_like || part.report.nose_deformation > kMaxPartNoseDeformation) continue;
      Fit f = fit_of_whole(std::move(part), target, region);
      f.report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      return f;
    }
    also = "; nor does either end of it (" + std::to_string(regions.size()) + " parts looked at)";
  }
  if (!whole.report.head_like && !options.force)
    throw FormatError(target_name, "does not look like a head: " + whole.report.verdict + also + " (--force keeps the fit)");
  return whole;
}

}  // namespace codetalker::retarget
