#include "geometry/align.h"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>

namespace codetalker::geometry {

Similarity Similarity::inverse() const {
  Similarity inv;
  inv.scale = 1 / scale;
  inv.rotation = rotation.transpose();
  inv.translation = -(inv.scale * (inv.rotation * translation));
  return inv;
}

Similarity fit_similarity(const Points& src, const Points& dst, const std::vector<double>* weights, bool scaling) {
  double wsum = 0;
  Eigen::Vector3d ms = Eigen::Vector3d::Zero(), md = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights ? (*weights)[i] : 1.0;
    ms += w * src[i], md += w * dst[i], wsum += w;
  }
  Similarity s;
  if (!(wsum > 0)) return s;
  ms /= wsum, md /= wsum;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  double var = 0;
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights ? (*weights)[i] : 1.0;
    cov += w * (dst[i] - md) * (src[i] - ms).transpose();
    var += w * (src[i] - ms).squaredNorm();
  }
  cov /= wsum, var /= wsum;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) d(2, 2) = -1;
  s.rotation = svd.matrixU() * d * svd.matrixV().transpose();
  s.scale = scaling && var > 0 ? (svd.singularValues().asDiagonal() * d).trace() / var : 1.0;
  if (!(s.scale > 0)) s.scale = 1;
  s.translation = md - s.scale * (s.rotation * ms);
  return s;
}

namespace {

// Every `step`-th point, at most `limit` of them.
Points sample(const Points& p, size_t limit) {
  const size_t step = std::max<size_t>(1, p.size() / limit);
  Points out;
  for (size_t i = 0; i < p.size(); i += step) out.push_back(p[i]);
  return out;
}

struct Frame {
  Eigen::Vector3d centre;
  Eigen::Matrix3d axes;  // columns: principal axes, decreasing variance, right-handed
  Eigen::Vector3d spread;
};

Frame principal_frame(const Points& p) {
  Frame f;
  f.centre = Eigen::Vector3d::Zero();
  for (const auto& v : p) f.centre += v;
  f.centre /= static_cast<double>(std::max<size_t>(1, p.size()));
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& v : p) cov += (v - f.centre) * (v - f.centre).transpose();
  cov /= static_cast<double>(std::max<size_t>(1, p.size()));
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  for (int k = 0; k < 3; ++k) {
    f.axes.col(k) = eig.eigenvectors().col(2 - k);
    f.spread[k] = std::sqrt(std::max(0.0, eig.eigenvalues()[2 - k]));
  }
  if (f.axes.determinant() < 0) f.axes.col(2) *= -1;
  return f;
}

// Trimmed mean of the smallest `keep` fraction.
double trimmed_mean(std::vector<double> d, double keep) {
  if (d.empty()) return 0;
  const size_t n = std::max<size_t>(1, static_cast<size_t>(keep * static_cast<double>(d.size())));
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(n - 1), d.end());
  double s = 0;
  for (size_t i = 0; i < n; ++i) s += d[i];
  return s / static_cast<double>(n);
}

// How well the two surfaces overlap under s: the fraction of source samples with a target
// point within `tol` whose normal agrees, times the same fraction of target samples. A
// wrong orientation, a shrunk or a blown-up source all leave one of them low.
double overlap(const Points& source_sample, const Surface& source, const Points& target_sample, const Surface& target,
               const Similarity& s, double tol) {
  const Similarity inv = s.inverse();
  auto fraction = [&](const Points& sample, const Surface& from, const Surface& onto, const Similarity& map, double scale) {
    int good = 0;
    for (const auto& p : sample) {
      const int v = from.nearest_vertex(p);
      const Eigen::Vector3d n = map.rotation * from.normals()[static_cast<size_t>(v)];
      const SurfacePoint c = onto.closest(map.apply(p));
      if (c.distance * scale < tol && std::abs(n.dot(onto.normal_at(c))) > 0.5) ++good;  // windings may differ
    }
    return sample.empty() ? 0.0 : static_cast<double>(good) / static_cast<double>(sample.size());
  };
  return fraction(source_sample, source, target, s, 1.0) * fraction(target_sample, target, source, inv, s.scale);
}

}  // namespace

Similarity refine_similarity(const Points& source_sample, const Surface& source, const Points& target_sample,
                             const Surface& target, Similarity s, int iterations, double keep, double* residual,
                             int directions) {
  for (int it = 0; it <= iterations; ++it) {
    Points src, dst;
    std::vector<double> dist;
    const Similarity inv = s.inverse();
    for (const auto& p : source_sample) {  // source -> target
      const Eigen::Vector3d q = s.apply(p);
      const SurfacePoint c = target.closest(q);
      src.push_back(p), dst.push_back(c.point), dist.push_back(c.distance);
    }
    const size_t n_forward = src.size();
    for (const auto& q : target_sample) {  // target -> source
      const SurfacePoint c = source.closest(inv.apply(q));
      src.push_back(c.point), dst.push_back(q), dist.push_back(c.distance * s.scale);
    }
    // Each direction trimmed on its own (a partial mesh matches badly in one of them).
    std::vector<double> forward(dist.begin(), dist.begin() + static_cast<std::ptrdiff_t>(n_forward));
    std::vector<double> backward(dist.begin() + static_cast<std::ptrdiff_t>(n_forward), dist.end());
    const double tf = trimmed_mean(forward, keep), tb = trimmed_mean(backward, keep);
    if (residual) *residual = std::max(tf, tb);  // both directions must fit
    if (it == iterations) break;
    auto cut = [keep](std::vector<double> d) {
      if (d.empty()) return 0.0;
      const size_t k = std::min(d.size() - 1, static_cast<size_t>(keep * static_cast<double>(d.size())));
      std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(k), d.end());
      return d[k];
    };
    const double cf = cut(forward), cb = cut(backward);
    std::vector<double> w(dist.size());
    for (size_t i = 0; i < dist.size(); ++i) {
      const bool forward_pair = i < n_forward;
      const bool used = forward_pair ? (directions & kForward) : (directions & kBackward);
      w[i] = used && dist[i] <= (forward_pair ? cf : cb) ? 1.0 : 0.0;
    }
    s = fit_similarity(src, dst, &w);
  }
  return s;
}

std::vector<AlignResult> align_candidates(const Surface& source, const Surface& target, int count) {
  const Points ss = sample(source.vertices(), 200), ts = sample(target.vertices(), 200);
  const Points fine_s = sample(source.vertices(), 1500), fine_t = sample(target.vertices(), 1500);
  const Frame fs = principal_frame(source.vertices()), ft = principal_frame(target.vertices());
  const double scale0 = ft.spread.norm() / std::max(1e-12, fs.spread.norm());
  struct Scored { AlignResult result; double score; int directions; };
  std::vector<Scored> all;
  int index = 0;
  for (int perm = 0; perm < 6; ++perm)
    for (int signs = 0; signs < 8; ++signs) {
      static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
      Eigen::Matrix3d axes = Eigen::Matrix3d::Zero();
      for (int k = 0; k < 3; ++k) axes(perms[perm][k], k) = (signs >> k) & 1 ? -1 : 1;
      if (axes.determinant() < 0) continue;
      Similarity s;
      s.rotation = ft.axes * axes * fs.axes.transpose();
      s.scale = scale0;
      s.translation = ft.centre - s.scale * (s.rotation * fs.centre);
      // Two starts: centroids together, and (along the direction the source faces, +z by the
      // templates' convention, under this rotation) the frontmost points together — the nose
      // tips when the candidate is right, where centroids would sink a mask into a head.
      Similarity s_front = s;
      const Eigen::Vector3d front = s.rotation.col(2);
      double source_front = -1e300, target_front = -1e300;
      for (const auto& p : source.vertices()) source_front = std::max(source_front, front.dot(s.apply(p)));
      for (const auto& p : target.vertices()) target_front = std::max(target_front, front.dot(p));
      s_front.translation += (target_front - source_front) * front;
      // Pairs of one direction only, or both: a mask onto a whole head pulls well one way.
      for (const Similarity& start : {s, s_front})
        for (int directions : {kForward, kBackward, kForward | kBackward}) {
          AlignResult r;
          r.transform = refine_similarity(ss, source, ts, target, start, 6, 0.7, &r.residual, directions);
          r.candidate = index;
          all.push_back({r, overlap(ss, source, ts, target, r.transform, 0.02 * target.diagonal()), directions});
        }
      ++index;
    }
  std::sort(all.begin(), all.end(), [](const Scored& a, const Scored& b) { return a.score > b.score; });
  std::vector<AlignResult> out;
  for (const Scored& c : all) {
    bool distinct = true;  // more than 30 degrees from every orientation kept
    for (const AlignResult& o : out) {
      const double cos_angle = ((o.transform.rotation.transpose() * c.result.transform.rotation).trace() - 1) / 2;
      if (cos_angle > std::cos(30 * M_PI / 180)) distinct = false;
    }
    if (!distinct) continue;
    AlignResult r = c.result;
    r.transform = refine_similarity(fine_s, source, fine_t, target, r.transform, 10, 0.8, &r.residual, c.directions);
    out.push_back(r);
    if (static_cast<int>(out.size()) >= count) break;
  }
  return out;
}

AlignResult align_conventional(const Surface& source, const Surface& target, int size_axis) {
  const Points ss = sample(source.vertices(), 200), ts = sample(target.vertices(), 200);
  const Points fine_s = sample(source.vertices(), 1500), fine_t = sample(target.vertices(), 1500);
  auto extent = [](const Points& p, int axis, int* front) {
    double lo = 1e300, hi = -1e300;
    for (size_t i = 0; i < p.size(); ++i) {
      lo = std::min(lo, p[i][axis]);
      if (p[i][axis] > hi) hi = p[i][axis], *front = static_cast<int>(i);
    }
    return hi - lo;
  };
  int top = 0, source_nose = 0, target_nose = 0;
  const double ratio = extent(target.vertices(), size_axis, &top) / std::max(1e-12, extent(source.vertices(), size_axis, &top));
  extent(source.vertices(), 2, &source_nose);
  extent(target.vertices(), 2, &target_nose);
  Similarity s;
  s.scale = ratio;  // heights (or widths) alike; the frontmost points (nose tips) together
  s.translation = target.vertices()[static_cast<size_t>(target_nose)] - s.scale * source.vertices()[static_cast<size_t>(source_nose)];
  // Both directions, trimmed alike: with the orientation given, one direction alone lets
  // the scale drift (a face shrinks into a mask, a mask grows over a head).
  AlignResult best;
  best.transform = refine_similarity(ss, source, ts, target, s, 10, 0.7, &best.residual, kForward | kBackward);
  best.transform = refine_similarity(fine_s, source, fine_t, target, best.transform, 8, 0.7, &best.residual, kForward | kBackward);
  return best;
}

AlignResult align_similarity(const Surface& source, const Surface& target,
                             const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& landmarks) {
  if (landmarks.size() >= 3) {
    const Points ss = sample(source.vertices(), 2000), ts = sample(target.vertices(), 2000);
    Points a, b;
    for (const auto& [p, q] : landmarks) a.push_back(p), b.push_back(q);
    AlignResult best;
    best.transform = refine_similarity(ss, source, ts, target, fit_similarity(a, b), 10, 0.8, &best.residual, kForward | kBackward);
    return best;
  }
  return align_candidates(source, target, 1).front();
}

}  // namespace codetalker::geometry
