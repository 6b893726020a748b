// Reduced-precision matrix products for the approximate engine modes. A Bf16Weights holds
// bfloat16 copies of chosen float32 weights; while a Bf16Scope holding it is active on the
// calling thread, nn::linear() runs the products of those weights in bfloat16 (8-bit mantissa
// inputs, float accumulation, a bfloat16 result widened to float; bias and everything around
// the product stay float32) through LibTorch's oneDNN kernels, which use AVX512-BF16 where the
// CPU has it: ~3.4x a float32 product of many rows and ~7x one of a few rows on this project's
// 2-core Zen 5 (docs/INFERENCE.md). Everywhere else, and for weights it does not hold, the
// product is the layer's own float32 one. Exact mode never opens a scope.
#pragma once

#include <torch/nn/modules/linear.h>

#include <unordered_map>

namespace codetalker::nn {

// Whether bfloat16 products are worth it here: the CPU has AVX512-BF16 (without it LibTorch's
// bfloat16 products are emulated and slower than float32 ones).
bool bf16_products_available();

class Bf16Weights {
 public:
  // Adds a copy of w (a float32 CPU matrix); the copy is found again by w's storage.
  void add(const torch::Tensor& w);
  // The copy of w, or null when w was not added.
  const torch::Tensor* find(const torch::Tensor& w) const;
  int64_t bytes() const { return bytes_; }
  size_t size() const { return copies_.size(); }

 private:
  std::unordered_map<const void*, torch::Tensor> copies_;
  int64_t bytes_ = 0;
};

// Makes `w` the copies nn::linear() uses on this thread until destroyed (null: none; scopes nest).
class Bf16Scope {
 public:
  explicit Bf16Scope(const Bf16Weights* w);
  ~Bf16Scope();
  Bf16Scope(const Bf16Scope&) = delete;
  Bf16Scope& operator=(const Bf16Scope&) = delete;
  static const Bf16Weights* current();

 private:
  const Bf16Weights* previous_;
};

// x·Wᵀ + b of a Linear layer: in bfloat16 when a scope holds W, else as l->forward(x) computes it.
torch::Tensor linear(const torch::nn::Linear& l, const torch::Tensor& x);
// The same for a bare weight and an optional bias.
torch::Tensor linear(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);

}  // namespace codetalker::nn
