#include "codetalker/nn/bf16.h"

#include <ATen/ops/linear.h>

namespace codetalker::nn {

namespace {
thread_local const Bf16Weights* tls_current = nullptr;
}

bool bf16_products_available() {
  static const bool yes = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512bf16") != 0;
  }();
  return yes;
}

void Bf16Weights::add(const torch::Tensor& w) {
  TORCH_CHECK(w.device().is_cpu() && w.scalar_type() == torch::kFloat, "Bf16Weights: a float32 CPU weight");
  auto copy = w.detach().to(torch::kBFloat16).contiguous();
  bytes_ += copy.numel() * 2;
  copies_[w.data_ptr()] = std::move(copy);
}

const torch::Tensor* Bf16Weights::find(const torch::Tensor& w) const {
  if (!w.defined()) return nullptr;
  auto it = copies_.find(w.data_ptr());
  return it == copies_.end() ? nullptr : &it->second;
}

Bf16Scope::Bf16Scope(const Bf16Weights* w) : previous_(tls_current) { tls_current = w; }
Bf16Scope::~Bf16Scope() { tls_current = previous_; }
const Bf16Weights* Bf16Scope::current() { return tls_current; }

torch::Tensor linear(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b) {
  const torch::Tensor* w16 = tls_current && x.scalar_type() == torch::kFloat ? tls_current->find(w) : nullptr;
  if (!w16) return at::linear(x, w, b);
  auto y = at::linear(x.to(torch::kBFloat16), *w16).to(torch::kFloat);
  return b.defined() ? y.add_(b) : y;
}

torch::Tensor linear(const torch::nn::Linear& l, const torch::Tensor& x) { return linear(x, l->weight, l->bias); }

}  // namespace codetalker::nn
