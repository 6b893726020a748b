// Morph targets of a vertex animation (src/export/morphs.h, docs/EXPORT.md).
#include "morphs.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

namespace codetalker::exporter::detail {

double bbox_diagonal(const std::vector<float>& v) {
  double lo[3], hi[3];
  for (int c = 0; c < 3; ++c) lo[c] = hi[c] = v[size_t(c)];
  for (size_t i = 0; i < v.size(); i += 3)
    for (size_t c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], double(v[i + c]));
      hi[c] = std::max(hi[c], double(v[i + c]));
    }
  return std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                   (hi[2] - lo[2]) * (hi[2] - lo[2]));
}


// Max over frames and vertices of the distance between base + weights · targets (from the
// float32 values of the file, summed in double) and the input frames; in column blocks, so
// that no T × V*3 double array is made.
double max_vertex_error(const Motion& in, const Morphs& m) {
  torch::NoGradGuard no_grad;
  const int64_t T = in.num_frames, N = int64_t(in.base.size()), K = m.count;
  torch::Tensor W = torch::from_blob(const_cast<float*>(m.weights.data()), {T, K}, torch::kFloat32).to(torch::kFloat64);
  torch::Tensor P = torch::from_blob(const_cast<float*>(m.targets.data()), {K, N}, torch::kFloat32);
  torch::Tensor X = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32);
  torch::Tensor B = torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32);
  constexpr int64_t kBlock = 3 * 2048;
  double worst = 0;
  for (int64_t c = 0; c < N; c += kBlock) {
    const int64_t e = std::min(N, c + kBlock);
    torch::Tensor E = W.mm(P.slice(1, c, e).to(torch::kFloat64))
                          .add_(B.slice(1, c, e).to(torch::kFloat64))
                          .sub_(X.slice(1, c, e).to(torch::kFloat64));
    worst = std::max(worst, E.view({T, (e - c) / 3, 3}).square().sum(-1).max().item<double>());
  }
  return std::sqrt(worst);
}

static float max_vertex_norm(const torch::Tensor& R) {
  return std::sqrt(R.view({R.size(0), R.size(1) / 3, 3}).square().sum(-1).max().item<float>());
}

// One target per frame: frame t = base + target t, weights one-hot.
static Morphs frame_targets(const Motion& in) {
  const int64_t T = in.num_frames, N = int64_t(in.base.size());
  Morphs m;
  m.count = T;
  m.targets.resize(size_t(T * N));
  for (int64_t t = 0; t < T; ++t)
    for (int64_t j = 0; j < N; ++j) m.targets[size_t(t * N + j)] = in.frames[t * N + j] - in.base[size_t(j)];
  m.weights.assign(size_t(T * T), 0.0f);
  for (int64_t t = 0; t < T; ++t) m.weights[size_t(t * T + t)] = 1.0f;
  return m;
}

// A fixed pseudo-random N × b matrix, uniform in [-1, 1) (splitmix64): the same test
// vectors on every run and thread.
static torch::Tensor test_matrix(int64_t n, int64_t b, uint64_t seed) {
  std::vector<float> v(size_t(n * b));
  uint64_t x = seed;
  for (float& f : v) {
    uint64_t z = (x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    f = float(double(z >> 40) / double(1ull << 23) - 1.0);
  }
  return torch::from_blob(v.data(), {n, b}, torch::kFloat32).clone();
}

// PCA of the displacements D = frames - base (uncentred: weights 0 are the rest face).
// T × V*3 is large (a minute of VOCASET is 1800 × 15069) and the wanted rank small, so the
// principal subspace is found by a blocked randomized range finder (Halko, Martinsson &
// Tropp 2011, Alg. 4.2 with one power iteration) on the residual R = D - Q Qᵀ D: blocks of
// 8, 16, 32, 64, 64, … orthonormal columns are added to Q until the max vertex error of R is
// within the tolerance (or K columns for a fixed basis, plus 8 for accuracy). Inside span(Q)
// the exact PCA follows (eigh of the small (Qᵀ D)(Qᵀ D)ᵀ), and the basis is cut back, by
// bisection, to the fewest leading components that still meet the tolerance. Target k is m_k · u_kᵀ D and its
// weights u_k / m_k, with m_k the entry of u_k of largest magnitude (weights in [-1, 1], the
// largest +1: the sign is fixed).
static Morphs pca_targets(const Motion& in, double tolerance_abs) {
  torch::NoGradGuard no_grad;
  const int64_t T = in.num_frames, N = int64_t(in.base.size());
  const bool fixed = in.basis > 0;
  const int64_t want = fixed ? std::min(in.basis, T) : T;         // components returned at most
  const int64_t span = fixed ? std::min(want + 8, T) : T;          // columns of Q at most
  torch::Tensor R = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32).clone();
  R.sub_(torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32));
  std::vector<torch::Tensor> qs, ps;
  int64_t K = 0, block = 8;
  float err = max_vertex_norm(R);
  while (K < span && (fixed || K == 0 || err > tolerance_abs)) {
    const int64_t b = std::min(block, span - K);
    torch::Tensor Y = std::get<0>(torch::linalg_qr(R.mm(test_matrix(N, b, uint64_t(K) + 1))));
    Y = R.mm(R.t().mm(Y));  // one power iteration: the leading directions stand out
    for (const torch::Tensor& q : qs) Y.sub_(q.mm(q.t().mm(Y)));  // orthogonal to Q (the residual's range already
    for (const torch::Tensor& q : qs) Y.sub_(q.mm(q.t().mm(Y)));  // is, up to rounding: twice is enough)
    torch::Tensor Qb = std::get<0>(torch::linalg_qr(Y));
    torch::Tensor Pb = Qb.t().mm(R);  // Q_bᵀ D = Q_bᵀ R, as Q_b ⟂ Q
    R.addmm_(Qb, Pb, 1.0f, -1.0f);
    qs.push_back(Qb);
    ps.push_back(Pb);
    K += b;
    block = std::min<int64_t>(2 * block, 64);
    err = max_vertex_norm(R);
  }
  // The PCA inside span(Q): Qᵀ D = E Σ Vᵀ, so D ≈ (Q E)(Eᵀ Qᵀ D), columns by decreasing variance.
  torch::Tensor Q = torch::cat(qs, 1).to(torch::kFloat64), P = torch::cat(ps, 0).to(torch::kFloat64);
  torch::Tensor lambda, E;
  std::tie(lambda, E) = torch::linalg_eigh(P.mm(P.t()));
  E = E.flip(1);
  torch::Tensor U = Q.mm(E).to(torch::kFloat32).contiguous();
  P = E.t().mm(P).to(torch::kFloat32).contiguous();
  // Fix each column's sign: its entry of largest magnitude is positive.
  torch::Tensor peak = U.gather(0, U.abs().argmax(0, true));  // 1 × K
  torch::Tensor sign = peak.sign().where(peak != 0, torch::ones_like(peak));
  U.mul_(sign);
  P.mul_(sign.t());
  peak = peak.abs();

  int64_t k = std::min(K, want);
  if (!fixed && err <= tolerance_abs) {
    // R is the residual of all K components; the error of the first k is that of
    // R + Σ_{j>=k} u_j p_j. Bisect for the fewest that meet the tolerance, from below the
    // k whose root-mean-square vertex error (a lower bound of the max: the residual's energy
    // is |R|² + Σ_{j>=k} |p_j|²) is already too large.
    const double rr = R.square().sum().item<double>(), limit = tolerance_abs * tolerance_abs * double(T * (N / 3));
    torch::Tensor pp = P.square().sum(1).to(torch::kFloat64);
    auto energy = pp.accessor<double, 1>();
    int64_t lo = 0, hi = K;  // lo: too few (0 never does), hi: enough
    double tail = rr;
    for (int64_t j = K - 1; j >= 1; --j) {
      tail += energy[j];
      if (tail > limit) {
        lo = j;
        break;
      }
    }
    while (hi - lo > 1) {
      const int64_t mid = (lo + hi) / 2;
      if (max_vertex_norm(torch::addmm(R, U.slice(1, mid, K), P.slice(0, mid, K))) <= tolerance_abs) hi = mid;
      else lo = mid;
    }
    k = hi;
  }
  auto to_morphs = [&](int64_t count) {
    Morphs m;
    m.count = count;
    torch::Tensor scale = peak.slice(1, 0, count);  // 1 × count
    torch::Tensor w = U.slice(1, 0, count).div(scale).contiguous();
    torch::Tensor p = P.slice(0, 0, count).mul(scale.t()).contiguous();
    m.weights.assign(w.data_ptr<float>(), w.data_ptr<float>() + T * count);
    m.targets.assign(p.data_ptr<float>(), p.data_ptr<float>() + count * N);
    return m;
  };
  Morphs m = to_morphs(k);
  // Rounding (of the residual in float32, of the stored values) can leave the file's
  // reconstruction just past the tolerance: then one more component, while there are some.
  while (!fixed && k < K && max_vertex_error(in, m) > tolerance_abs) m = to_morphs(++k);
  return m;
}

Morphs morph_targets(const Motion& in, double tolerance_abs) {
  return in.basis == 0 ? frame_targets(in) : pca_targets(in, tolerance_abs);
}

}  // namespace codetalker::exporter::detail
