// Retarget: the fit as one sparse operator on displacements,
//   target(t) = target_rest + A (source(t) - source_rest),
// A (3 Vt x 3 Vs) holding, for target vertex j and each corner k of its source triangle,
// weight_j * bary_jk * scale * R: the source motion interpolated on the fitted surface,
// rotated and scaled into the target's frame, fading out far from the source.
#include <Eigen/Sparse>

#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/retarget.h"

namespace codetalker::retarget {

struct Retarget::Impl {
  Fit fit;
  Eigen::SparseMatrix<float, Eigen::RowMajor> op;
};

namespace {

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

}  // namespace

Retarget::Retarget(const std::string& fit_path) : Retarget(read_fit(fit_path)) {}
Retarget::Retarget(Fit f) : impl_(std::make_unique<Impl>()) {
  impl_->op = build_operator(f);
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
