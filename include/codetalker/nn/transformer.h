// Building blocks of CodeTalker's stage-I transformer (the released
// `models/lib/base_models.py`), with the released module names so state-dict
// keys match: `net.{2i}.fn.norm`, `net.{2i}.fn.fn.to_qkv`, `net.{2i+1}.fn.fn.l1`, ...
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>

namespace codetalker::nn {

// Sinusoids of the original PositionalEncoding: pe[pos, 2k] = sin(pos·div_k), pe[pos, 2k+1] = cos(pos·div_k),
// div_k = exp(-ln(10000)·2k/d). Computed in float32 as the original does.
torch::Tensor sinusoid_table(int64_t positions, int64_t d);

// `PositionalEncoding` of the original: buffer `pe` (max_len, 1, d). Its
// forward adds `pe[:x.size(0)]` to a batch-first tensor — i.e. the encoding of
// position b to every frame of batch item b (position 0 at batch 1) — then dropout.
class PositionalEncodingImpl : public torch::nn::Module {
 public:
  PositionalEncodingImpl(int64_t d, double dropout = 0.1, int64_t max_len = 5000);
  torch::Tensor forward(const torch::Tensor& x);
  torch::Tensor pe;
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(PositionalEncoding);

// Multi-head self-attention without mask; scale = dim^-0.5 (not head_dim^-0.5).
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int64_t dim, int64_t heads);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear to_qkv{nullptr}, to_out{nullptr};
  int64_t heads;
  double scale;
};
TORCH_MODULE(Attention);

// l2(gelu_tanh(l1(x))).
class MLPImpl : public torch::nn::Module {
 public:
  MLPImpl(int64_t dim, int64_t hidden);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear l1{nullptr}, l2{nullptr};
};
TORCH_MODULE(MLP);

// Pre-norm residual wrapper: x + fn(norm(x)), named `fn.norm` / `fn.fn` as the
// original's Residual(PreNorm(dim, fn)).
template <typename Inner>
class PreNormResidualImpl : public torch::nn::Module {
 public:
  PreNormResidualImpl(int64_t dim, Inner inner);
  torch::Tensor forward(const torch::Tensor& x) { return inner_->forward(norm_->forward(x)) + x; }
  const torch::nn::LayerNorm& norm() const { return norm_; }
  const Inner& inner() const { return inner_; }

 private:
  // The extra level reproduces the `fn.` prefix of the Residual wrapper.
  torch::nn::LayerNorm norm_{nullptr};
  Inner inner_{nullptr};
};

// Pre-norm transformer without final norm: blocks stored as `net.0`, `net.1`, ...
class TransformerImpl : public torch::nn::Module {
 public:
  TransformerImpl(int64_t dim, int64_t layers, int64_t heads, int64_t mlp_dim);
  torch::Tensor forward(torch::Tensor x);

  // The blocks of layer i, for the incremental inference engine (src/infer).
  struct LayerParts {
    torch::nn::LayerNorm attn_norm{nullptr};
    Attention attn{nullptr};
    torch::nn::LayerNorm mlp_norm{nullptr};
    MLP mlp{nullptr};
  };
  std::vector<LayerParts> layer_parts() const;

 private:
  struct Layer {
    std::shared_ptr<PreNormResidualImpl<Attention>> attn;
    std::shared_ptr<PreNormResidualImpl<MLP>> mlp;
  };
  std::vector<Layer> layers_;
  torch::nn::ModuleList net_;
};
TORCH_MODULE(Transformer);

}  // namespace codetalker::nn
