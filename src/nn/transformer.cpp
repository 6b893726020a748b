#include "codetalker/nn/transformer.h"

#include <torch/nn/functional/activation.h>

#include <cmath>

#include "codetalker/nn/bf16.h"
#include "codetalker/nn/skip_init.h"

namespace codetalker::nn {

torch::Tensor sinusoid_table(int64_t positions, int64_t d) {
  auto position = torch::arange(0, positions, torch::kFloat).unsqueeze(1);
  auto div_term = torch::exp(torch::arange(0, d, 2, torch::kFloat) * static_cast<float>(-std::log(10000.0) / d));
  auto pe = torch::zeros({positions, d});
  using torch::indexing::None;
  using torch::indexing::Slice;
  pe.index_put_({Slice(), Slice(0, None, 2)}, torch::sin(position * div_term));
  pe.index_put_({Slice(), Slice(1, None, 2)}, torch::cos(position * div_term));
  return pe;
}

PositionalEncodingImpl::PositionalEncodingImpl(int64_t d, double p, int64_t max_len) {
  dropout = register_module("dropout", torch::nn::Dropout(p));
  // A persistent buffer: constructed for a strict load, the checkpoint's copy replaces it.
  pe = register_buffer("pe", SkipRandomInit::active() ? torch::empty({max_len, 1, d})
                                                      : sinusoid_table(max_len, d).unsqueeze(1));
}

torch::Tensor PositionalEncodingImpl::forward(const torch::Tensor& x) {
  // Quirk kept on purpose: indexes pe by the batch dimension of a batch-first input.
  return dropout->forward(x + pe.slice(0, 0, x.size(0)));
}

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads_) : heads(heads_), scale(std::pow(dim, -0.5)) {
  to_qkv = register_module("to_qkv", torch::nn::Linear(torch::nn::LinearOptions(dim, dim * 3).bias(false)));
  to_out = register_module("to_out", torch::nn::Linear(dim, dim));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x) {
  const int64_t B = x.size(0), T = x.size(1), D = x.size(2);
  // "... n (qkv h d) -> qkv ... h n d"
  auto qkv = linear(to_qkv, x).view({B, T, 3, heads, D / heads}).permute({2, 0, 3, 1, 4});
  auto q = qkv[0], k = qkv[1], v = qkv[2];
  auto attn = torch::softmax(torch::matmul(q, k.transpose(-1, -2)) * scale, -1);
  auto out = torch::matmul(attn, v).permute({0, 2, 1, 3}).reshape({B, T, D});
  return linear(to_out, out);
}

MLPImpl::MLPImpl(int64_t dim, int64_t hidden) {
  l1 = register_module("l1", torch::nn::Linear(dim, hidden));
  l2 = register_module("l2", torch::nn::Linear(hidden, dim));
}

torch::Tensor MLPImpl::forward(const torch::Tensor& x) {
  return linear(l2, torch::gelu(linear(l1, x), "tanh"));
}

template <typename Inner>
PreNormResidualImpl<Inner>::PreNormResidualImpl(int64_t dim, Inner inner) {
  // Residual(PreNorm(...)): the residual level owns `fn`, the pre-norm level `norm` and `fn`.
  auto prenorm = std::make_shared<torch::nn::Module>();
  norm_ = prenorm->register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(1e-5)));
  inner_ = prenorm->register_module("fn", inner);
  register_module("fn", prenorm);
}

template class PreNormResidualImpl<Attention>;
template class PreNormResidualImpl<MLP>;

TransformerImpl::TransformerImpl(int64_t dim, int64_t layers, int64_t heads, int64_t mlp_dim) {
  net_ = register_module("net", torch::nn::ModuleList());
  for (int64_t i = 0; i < layers; ++i) {
    Layer l;
    l.attn = std::make_shared<PreNormResidualImpl<Attention>>(dim, Attention(dim, heads));
    l.mlp = std::make_shared<PreNormResidualImpl<MLP>>(dim, MLP(dim, mlp_dim));
    net_->push_back(l.attn);
    net_->push_back(l.mlp);
    layers_.push_back(l);
  }
}

std::vector<TransformerImpl::LayerParts> TransformerImpl::layer_parts() const {
  std::vector<LayerParts> out;
  for (const auto& l : layers_) out.push_back({l.attn->norm(), l.attn->inner(), l.mlp->norm(), l.mlp->inner()});
  return out;
}

torch::Tensor TransformerImpl::forward(torch::Tensor x) {
  for (auto& l : layers_) {
    x = l.attn->forward(x);
    x = l.mlp->forward(x);
  }
  return x;
}

}  // namespace codetalker::nn
