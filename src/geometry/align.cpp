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

Similarity fit_similarity(const Points& src, const Points& dst, const std::vector<double>* weights) {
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
  s.scale = var > 0 ? (svd.singularValues().asDiagonal() * d).trace() / var : 1.0;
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

}  // namespace

Similarity refine_similarity(const Points& source_sample, const Surface& source, const Points& target_sample,
                             const Surface& target, Similarity s, int iterations, double keep, double* residual) {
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
    for (size_t i = 0; i < dist.size(); ++i) w[i] = dist[i] <= (i < n_forward ? cf : cb) ? 1.0 : 0.0;
    s = fit_similarity(src, dst, &w);
  }
  return s;
}

AlignResult align_similarity(const Surface& source, const Surface& target,
                             const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& landmarks) {
  const Points ss = sample(source.vertices(), 600), ts = sample(target.vertices(), 600);
  AlignResult best;
  best.residual = std::numeric_limits<double>::infinity();
  if (landmarks.size() >= 3) {
    Points a, b;
    for (const auto& [p, q] : landmarks) a.push_back(p), b.push_back(q);
    best.transform = refine_similarity(ss, source, ts, target, fit_similarity(a, b), 10, 0.8, &best.residual);
    return best;
  }
  const Frame fs = principal_frame(source.vertices()), ft = principal_frame(target.vertices());
  const double scale0 = ft.spread.norm() / std::max(1e-12, fs.spread.norm());
  int index = 0;
  for (int perm = 0; perm < 6; ++perm)
    for (int signs = 0; signs < 8; ++signs) {
      static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
      Eigen::Matrix3d p = Eigen::Matrix3d::Zero();
      for (int k = 0; k < 3; ++k) p(perms[perm][k], k) = (signs >> k) & 1 ? -1 : 1;
      if (p.determinant() < 0) continue;
      Similarity s;
      s.rotation = ft.axes * p * fs.axes.transpose();
      s.scale = scale0;
      s.translation = ft.centre - s.scale * (s.rotation * fs.centre);
      double residual = 0;
      s = refine_similarity(ss, source, ts, target, s, 12, 0.7, &residual);
      if (residual < best.residual) best.transform = s, best.residual = residual, best.candidate = index;
      ++index;
    }
  best.transform = refine_similarity(ss, source, ts, target, best.transform, 15, 0.8, &best.residual);
  return best;
}

}  // namespace codetalker::geometry
