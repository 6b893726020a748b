#include "box_qp.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

namespace codetalker::rig {

namespace {

double objective(const Eigen::MatrixXd& H, const Eigen::VectorXd& b, const Eigen::VectorXd& w) {
  return 0.5 * w.dot(H * w) - b.dot(w);
}

}  // namespace

int solve_box_qp(const Eigen::MatrixXd& H, const Eigen::VectorXd& b, Eigen::VectorXd& w,
                 const BoxQpOptions& options) {
  const Eigen::Index n = b.size();
  w = w.cwiseMax(0.0).cwiseMin(1.0);
  std::vector<Eigen::Index> free;
  free.reserve(static_cast<size_t>(n));
  std::vector<char> held(static_cast<size_t>(n));
  Eigen::MatrixXd Hf;
  Eigen::VectorXd gf, p(n), trial(n);
  Eigen::LLT<Eigen::MatrixXd> llt;
  int it = 0;
  while (it < options.max_iterations) {
    ++it;
    const Eigen::VectorXd g = H * w - b;
    // How far a (diagonally scaled) gradient step would move, projected: 0 at the optimum. It
    // also sizes the band near a bound in which a variable counts as held (Bertsekas's epsilon).
    double stationarity = 0;
    for (Eigen::Index i = 0; i < n; ++i)
      stationarity = std::max(stationarity, std::abs(w[i] - std::clamp(w[i] - g[i] / H(i, i), 0.0, 1.0)));
    if (stationarity <= options.tolerance) break;
    const double eps = std::min(1e-3, stationarity);
    free.clear();
    for (Eigen::Index i = 0; i < n; ++i) {
      held[i] = (w[i] <= eps && g[i] > 0) || (w[i] >= 1 - eps && g[i] < 0);
      if (!held[i]) free.push_back(i);
    }
    p.setZero();
    if (!free.empty()) {
      const auto m = static_cast<Eigen::Index>(free.size());
      Hf.resize(m, m);
      gf.resize(m);
      for (Eigen::Index r = 0; r < m; ++r) {
        gf[r] = g[free[r]];
        for (Eigen::Index c = 0; c < m; ++c) Hf(r, c) = H(free[r], free[c]);
      }
      llt.compute(Hf);
      const Eigen::VectorXd pf = llt.solve(-gf);
      for (Eigen::Index r = 0; r < m; ++r) p[free[r]] = pf[r];
    }
    // Held variables take a scaled gradient step (towards or onto their bound).
    for (Eigen::Index i = 0; i < n; ++i)
      if (held[i]) p[i] = -g[i] / H(i, i);
    const double f0 = objective(H, b, w);
    double alpha = 1;
    for (int back = 0; back < 40; ++back, alpha *= 0.5) {
      trial = (w + alpha * p).cwiseMax(0.0).cwiseMin(1.0);
      if (objective(H, b, trial) <= f0 + 1e-4 * g.dot(trial - w)) break;
    }
    const double moved = (trial - w).cwiseAbs().maxCoeff();
    w = trial;
    if (moved <= options.tolerance) break;
  }
  return it;
}

}  // namespace codetalker::rig
