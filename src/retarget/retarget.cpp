// Retarget: the fit as one sparse operator on displacements,
//   target(t) = target_rest + A (source(t) - source_rest),
// A (3 Vt x 3 Vs) holding, for target vertex j and each corner k of its source triangle,
// weight_j * bary_jk * scale * R: the source motion interpolated on the fitted surface,
// rotated and scaled into the target's frame, fading out far from the source.
//
// Separate pieces of the head mesh inside the head (gums, teeth, a tongue behind the lips,
// as facecap.glb's head has them) take no motion from the source's surface, which has no
// such parts: they would stay still, or be dragged by whatever skin lies nearest, while the
// lips part around them. They move rigidly instead, as a scene's teeth do (scene_motion.h):
// each piece below the lip line with the jaw (a rigid motion fitted per frame to the chin),
// the others with the skull.
#include <Eigen/Geometry>
#include <Eigen/Sparse>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <utility>

#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "codetalker/retarget/scene_motion.h"
#include "geometry/align.h"

namespace codetalker::retarget {

struct Retarget::Impl {
  Fit fit;
  Eigen::SparseMatrix<float, Eigen::RowMajor> op;
  // The pieces inside: their target vertices, what each follows, and the rigid motions'
  // source (a SceneMotion whose head is the rest of the target: `reached` vertices).
  std::vector<int32_t> inside, reached;
  std::vector<Follow> follows;
  std::unique_ptr<SceneMotion> motion;
  // The jaw's anchors: target vertices of the chin, below every piece that follows the jaw
  // (bone under little skin; the lips and cheeks around the mouth move on their own).
  std::vector<int32_t> chin;
};

namespace {

constexpr size_t kMinChinAnchors = 12;
constexpr double kOnSourceSurface = 0.002;  // mean offset, of the target's diagonal (a remeshed source: 0.05 %)
constexpr int kGrid = 64;                   // cells a side of the ray grids
constexpr size_t kRaySamples = 24;          // vertices of a piece whose rays are cast

Eigen::SparseMatrix<float, Eigen::RowMajor> build_operator(const Fit& f) {
  const int64_t vt = static_cast<int64_t>(f.target_rest.size() / 3), vs = f.source.vertices;
  std::vector<Eigen::Triplet<float>> t;
  t.reserve(static_cast<size_t>(vt) * 27);
  for (int64_t j = 0; j < vt; ++j) {
    const double w = f.weight[static_cast<size_t>(j)];
    if (w <= 0) continue;
    for (int k = 0; k < 3; ++k) {
      const int64_t v = f.corner[static_cast<size_t>(3 * j + k)];
      const double b = w * f.bary[static_cast<size_t>(3 * j + k)] * f.scale;
      if (b == 0) continue;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
          t.emplace_back(static_cast<int>(3 * j + r), static_cast<int>(3 * v + c), static_cast<float>(b * f.rotation[r * 3 + c]));
    }
  }
  Eigen::SparseMatrix<float, Eigen::RowMajor> a(static_cast<int>(3 * vt), static_cast<int>(3 * vs));
  a.setFromTriplets(t.begin(), t.end());
  return a;
}

// Whether the ray from p along d crosses triangle (a, b, c) in front of p (Moller-Trumbore).
bool ray_hits(const Eigen::Vector3d& p, const Eigen::Vector3d& d, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
              const Eigen::Vector3d& c) {
  const Eigen::Vector3d e1 = b - a, e2 = c - a, h = d.cross(e2);
  const double det = e1.dot(h);
  if (std::abs(det) < 1e-300) return false;
  const Eigen::Vector3d s = p - a;
  const double u = s.dot(h) / det;
  if (u < 0 || u > 1) return false;
  const Eigen::Vector3d q = s.cross(e1);
  const double v = d.dot(q) / det;
  return v >= 0 && u + v <= 1 && e2.dot(q) / det > 0;
}

// Triangles binned by their shadow on the plane of two axes: a ray along the third axis
// (either way) meets only the triangles of its cell.
class RayGrid {
 public:
  RayGrid(const std::vector<Eigen::Vector3d>& points, const std::vector<std::array<int32_t, 3>>& triangles,
          const Eigen::Vector3d& u, const Eigen::Vector3d& v)
      : points_(points), triangles_(triangles), u_(u), v_(v), cells_(kGrid * kGrid) {
    lo_ = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity()), hi_ = -lo_;
    for (const auto& p : points) lo_ = lo_.cwiseMin(flat(p)), hi_ = hi_.cwiseMax(flat(p));
    for (size_t t = 0; t < triangles.size(); ++t) {
      Eigen::Vector2d a = flat(points[size_t(triangles[t][0])]), b = a;
      for (int k = 1; k < 3; ++k) a = a.cwiseMin(flat(points[size_t(triangles[t][k])])), b = b.cwiseMax(flat(points[size_t(triangles[t][k])]));
      const auto [x0, y0] = cell(a);
      const auto [x1, y1] = cell(b);
      for (int x = x0; x <= x1; ++x)
        for (int y = y0; y <= y1; ++y) cells_[size_t(x * kGrid + y)].push_back(static_cast<int32_t>(t));
    }
  }
  bool hits(const Eigen::Vector3d& p, const Eigen::Vector3d& d) const {
    const Eigen::Vector2d q = flat(p);
    if ((q.array() < lo_.array()).any() || (q.array() > hi_.array()).any()) return false;
    const auto [x, y] = cell(q);
    for (int32_t t : cells_[size_t(x * kGrid + y)]) {
      const auto& tri = triangles_[size_t(t)];
      if (ray_hits(p, d, points_[size_t(tri[0])], points_[size_t(tri[1])], points_[size_t(tri[2])])) return true;
    }
    return false;
  }

 private:
  Eigen::Vector2d flat(const Eigen::Vector3d& p) const { return {p.dot(u_), p.dot(v_)}; }
  std::pair<int, int> cell(const Eigen::Vector2d& q) const {
    const Eigen::Vector2d r = ((q - lo_).array() / (hi_ - lo_).cwiseMax(1e-300).array() * kGrid).matrix();
    return {std::clamp(int(r.x()), 0, kGrid - 1), std::clamp(int(r.y()), 0, kGrid - 1)};
  }
  const std::vector<Eigen::Vector3d>& points_;
  const std::vector<std::array<int32_t, 3>>& triangles_;
  Eigen::Vector3d u_, v_;
  Eigen::Vector2d lo_, hi_;
  std::vector<std::vector<int32_t>> cells_;
};

}  // namespace

// The target's pieces inside the head: every piece but the largest whose vertices mostly
// have the largest piece's surface ahead of them (along the face's front direction) and to
// their left and right: teeth, gums, a tongue behind the lips, eyeballs in their sockets, a
// mouth cavity; not the back of the head, ears, brows or lashes, which lie outside it.
// Their vertices, in order (empty when there are none). The pieces the fitted source's
// surface lies on (the source has that part too) are not among them.
std::vector<int32_t> inside_pieces(const Fit& f) {
  int32_t count = 0;
  const std::vector<int32_t> piece = connected_pieces(f.target_rest, f.target_triangles, &count);
  if (count < 2) return {};
  std::vector<int64_t> size;
  const int32_t largest = largest_piece(piece, count, &size);
  const Eigen::Vector3d front(f.rotation[2], f.rotation[5], f.rotation[8]);  // R * (0, 0, 1)
  const Eigen::Vector3d side(f.rotation[0], f.rotation[3], f.rotation[6]);   // R * (1, 0, 0)
  const Eigen::Vector3d up(f.rotation[1], f.rotation[4], f.rotation[7]);     // R * (0, 1, 0)
  std::vector<Eigen::Vector3d> points(piece.size());
  for (size_t v = 0; v < piece.size(); ++v)
    points[v] = Eigen::Vector3d(f.target_rest[3 * v], f.target_rest[3 * v + 1], f.target_rest[3 * v + 2]);
  std::vector<std::array<int32_t, 3>> surface;  // the largest piece's triangles
  for (size_t t = 0; t + 2 < f.target_triangles.size(); t += 3)
    if (piece[size_t(f.target_triangles[t])] == largest)
      surface.push_back({f.target_triangles[t], f.target_triangles[t + 1], f.target_triangles[t + 2]});
  // Ahead and to both sides; not behind, where a head's mesh may be open (a throat, a mask).
  const RayGrid ahead(points, surface, side, up), across(points, surface, front, up);
  // Per piece, up to kRaySamples of its vertices, spread over its index range.
  std::vector<std::vector<size_t>> members(static_cast<size_t>(count));
  for (size_t v = 0; v < piece.size(); ++v) members[size_t(piece[v])].push_back(v);
  std::vector<bool> enclosed(static_cast<size_t>(count), false);
  for (int32_t p = 0; p < count; ++p) {
    if (p == largest) continue;
    const std::vector<size_t>& m = members[size_t(p)];
    const size_t n = std::min(m.size(), kRaySamples);
    size_t covered = 0;
    for (size_t k = 0; k < n; ++k) {
      const Eigen::Vector3d& q = points[m[k * m.size() / n]];
      covered += ahead.hits(q, front) && across.hits(q, side) && across.hits(q, -side);
    }
    enclosed[size_t(p)] = 2 * covered > n;
  }
  // A piece the fitted source's surface lies on (the source has that part too: the same
  // head's mouth cavity, remeshed) keeps the source's own motion.
  Eigen::Vector3d lo = points[0], hi = points[0];
  for (const auto& q : points) lo = lo.cwiseMin(q), hi = hi.cwiseMax(q);
  const double diagonal = (hi - lo).norm();
  std::vector<double> off(static_cast<size_t>(count), 0);
  for (size_t v = 0; v < piece.size(); ++v) off[static_cast<size_t>(piece[v])] += std::abs(f.offset[v]);
  std::vector<int32_t> out;
  for (size_t v = 0; v < piece.size(); ++v) {
    const auto p = static_cast<size_t>(piece[v]);
    if (enclosed[p] && off[p] / static_cast<double>(size[p]) > kOnSourceSurface * diagonal)
      out.push_back(static_cast<int32_t>(v));
  }
  return out;
}

Retarget::Retarget(const std::string& fit_path) : Retarget(read_fit(fit_path)) {}
Retarget::Retarget(Fit f) : impl_(std::make_unique<Impl>()) {
  impl_->op = build_operator(f);
  impl_->inside = inside_pieces(f);
  if (!impl_->inside.empty()) {
    // A scene of two meshes: the whole target (its surface finds the lip line) and the
    // pieces inside, named as a mouth mesh so that each piece follows the jaw or the skull
    // by its side of the lip line; the rigid motions fitted to the reached vertices only.
    const size_t vt = f.target_rest.size() / 3;
    std::vector<int32_t> index(vt, -1);
    io::Scene scene;
    scene.path = f.target_name;
    scene.meshes.resize(2);
    scene.meshes[0].name = "head";
    scene.meshes[0].positions = f.target_rest;
    scene.meshes[0].triangles = f.target_triangles;
    io::SceneMesh& inside = scene.meshes[1];
    inside.name = "mouth interior";
    for (int32_t j : impl_->inside) {
      index[static_cast<size_t>(j)] = static_cast<int32_t>(inside.positions.size() / 3);
      inside.positions.insert(inside.positions.end(), f.target_rest.begin() + 3 * j, f.target_rest.begin() + 3 * j + 3);
    }
    for (size_t t = 0; t + 2 < f.target_triangles.size(); t += 3) {
      const int32_t a = index[size_t(f.target_triangles[t])], b = index[size_t(f.target_triangles[t + 1])],
                    c = index[size_t(f.target_triangles[t + 2])];
      if (a >= 0 && b >= 0 && c >= 0) inside.triangles.insert(inside.triangles.end(), {a, b, c});
    }
    std::vector<float> reached_rest;
    for (size_t j = 0; j < vt; ++j)
      if (index[j] < 0) {
        impl_->reached.push_back(static_cast<int32_t>(j));
        reached_rest.insert(reached_rest.end(), f.target_rest.begin() + 3 * long(j), f.target_rest.begin() + 3 * long(j) + 3);
      }
    impl_->motion = std::make_unique<SceneMotion>(scene, 0, std::move(reached_rest), scene_motion_directions(f));
    impl_->follows = impl_->motion->follow(1);
    const Eigen::Vector3d up(f.rotation[1], f.rotation[4], f.rotation[7]);  // R * (0, 1, 0)
    const auto height = [&](size_t v) {
      return up.dot(Eigen::Vector3d(f.target_rest[3 * v], f.target_rest[3 * v + 1], f.target_rest[3 * v + 2]));
    };
    double lowest = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < impl_->inside.size(); ++i)
      if (impl_->follows[i] == Follow::Jaw) lowest = std::min(lowest, height(static_cast<size_t>(impl_->inside[i])));
    for (int32_t j : impl_->reached)
      if (height(static_cast<size_t>(j)) < lowest && f.weight[static_cast<size_t>(j)] >= 0.5f) impl_->chin.push_back(j);
    if (impl_->chin.size() < kMinChinAnchors) impl_->chin.clear();  // SceneMotion's jaw then
  }
  impl_->fit = std::move(f);
}
Retarget::~Retarget() = default;
Retarget::Retarget(Retarget&&) noexcept = default;
Retarget& Retarget::operator=(Retarget&&) noexcept = default;

int64_t Retarget::source_vertices() const { return impl_->fit.source.vertices; }
int64_t Retarget::target_vertices() const { return static_cast<int64_t>(impl_->fit.target_rest.size() / 3); }
const Fit& Retarget::fit() const { return impl_->fit; }

void Retarget::apply_frame(const float* source, float* target) const {
  const auto ns = static_cast<Eigen::Index>(impl_->fit.source_rest.size());
  const auto nt = static_cast<Eigen::Index>(impl_->fit.target_rest.size());
  Eigen::Map<const Eigen::VectorXf> s(source, ns), s0(impl_->fit.source_rest.data(), ns);
  Eigen::Map<const Eigen::VectorXf> t0(impl_->fit.target_rest.data(), nt);
  Eigen::Map<Eigen::VectorXf> out(target, nt);
  out.noalias() = impl_->op * (s - s0);
  out += t0;
  if (!impl_->motion) return;
  std::vector<float> reached(3 * impl_->reached.size());
  for (size_t i = 0; i < impl_->reached.size(); ++i)
    std::copy(target + 3 * impl_->reached[i], target + 3 * impl_->reached[i] + 3, reached.begin() + 3 * long(i));
  RigidMotion skull, jaw;
  impl_->motion->rigid_motions(reached.data(), &skull, &jaw);
  const std::vector<float>& rest = impl_->fit.target_rest;
  if (!impl_->chin.empty()) {
    geometry::Points from(impl_->chin.size()), to(impl_->chin.size());
    for (size_t i = 0; i < impl_->chin.size(); ++i) {
      const size_t v = static_cast<size_t>(impl_->chin[i]);
      from[i] = Eigen::Vector3d(rest[3 * v], rest[3 * v + 1], rest[3 * v + 2]);
      to[i] = Eigen::Vector3d(target[3 * v], target[3 * v + 1], target[3 * v + 2]);
    }
    const geometry::Similarity bone = geometry::fit_similarity(from, to, nullptr, /*scaling=*/false);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) jaw.rotation[3 * r + c] = bone.rotation(r, c);
      jaw.translation[r] = bone.translation[r];
    }
  }
  for (size_t i = 0; i < impl_->inside.size(); ++i) {
    const int32_t j = impl_->inside[i];
    (impl_->follows[i] == Follow::Jaw ? jaw : skull).apply(&rest[3 * size_t(j)], 1, target + 3 * j);
  }
}

const std::vector<int32_t>& Retarget::inside_vertices() const { return impl_->inside; }
int64_t Retarget::jaw_following_vertices() const {
  return static_cast<int64_t>(std::count(impl_->follows.begin(), impl_->follows.end(), Follow::Jaw));
}

std::vector<float> Retarget::apply(const float* frames, int64_t num_frames, int64_t width, const std::string& name) const {
  if (width != 3 * source_vertices())
    throw FormatError(name, "frames have " + std::to_string(width) + " values, the fit's source " +
                                std::to_string(source_vertices()) + " vertices (" + std::to_string(3 * source_vertices()) +
                                " values): the animation is not of the fit's source mesh");
  for (int64_t i = 0; i < num_frames * width; ++i)
    if (!std::isfinite(frames[i]))
      throw FormatError(name, "frame " + std::to_string(i / width) + " has a NaN or infinite value");
  const size_t out_width = static_cast<size_t>(3 * target_vertices());
  std::vector<float> out(static_cast<size_t>(num_frames) * out_width);
  for (int64_t t = 0; t < num_frames; ++t)
    apply_frame(frames + t * width, out.data() + static_cast<size_t>(t) * out_width);
  return out;
}

}  // namespace codetalker::retarget
