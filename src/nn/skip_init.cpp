// SkipRandomInit: the samplers become no-ops while the dispatch key CustomRNGKeyId (meant for
// out-of-tree RNG kernels; unused otherwise) is in this thread's included set. Every other
// operator falls through to its normal kernel.
#include "codetalker/nn/skip_init.h"

#include <ATen/ATen.h>
#include <torch/library.h>

namespace codetalker {

namespace {

using OptGen = c10::optional<at::Generator>;

at::Tensor& keep_uniform(at::Tensor& self, double, double, OptGen) { return self; }
at::Tensor& keep_normal(at::Tensor& self, double, double, OptGen) { return self; }
at::Tensor& keep_random_from(at::Tensor& self, int64_t, c10::optional<int64_t>, OptGen) { return self; }
at::Tensor& keep_random_to(at::Tensor& self, int64_t, OptGen) { return self; }
at::Tensor& keep_random(at::Tensor& self, OptGen) { return self; }
at::Tensor& keep_bernoulli_p(at::Tensor& self, double, OptGen) { return self; }
at::Tensor& keep_bernoulli_t(at::Tensor& self, const at::Tensor&, OptGen) { return self; }
at::Tensor& keep_exponential(at::Tensor& self, double, OptGen) { return self; }
at::Tensor& keep_geometric(at::Tensor& self, double, OptGen) { return self; }

}  // namespace

SkipRandomInit::SkipRandomInit() : guard_(c10::DispatchKeySet(c10::DispatchKey::CustomRNGKeyId)) {}

bool SkipRandomInit::active() { return c10::impl::tls_is_dispatch_key_included(c10::DispatchKey::CustomRNGKeyId); }

}  // namespace codetalker

TORCH_LIBRARY_IMPL(_, CustomRNGKeyId, m) { m.fallback(torch::CppFunction::makeFallthrough()); }

TORCH_LIBRARY_IMPL(aten, CustomRNGKeyId, m) {
  using namespace codetalker;
  m.impl("uniform_", TORCH_FN(keep_uniform));
  m.impl("normal_", TORCH_FN(keep_normal));
  m.impl("random_.from", TORCH_FN(keep_random_from));
  m.impl("random_.to", TORCH_FN(keep_random_to));
  m.impl("random_", TORCH_FN(keep_random));
  m.impl("bernoulli_.float", TORCH_FN(keep_bernoulli_p));
  m.impl("bernoulli_.Tensor", TORCH_FN(keep_bernoulli_t));
  m.impl("exponential_", TORCH_FN(keep_exponential));
  m.impl("geometric_", TORCH_FN(keep_geometric));
  m.impl("cauchy_", TORCH_FN(keep_normal));
  m.impl("log_normal_", TORCH_FN(keep_normal));
}
