// Stage I of CodeTalker: the VQ motion autoencoder, as the released
// `models/stage1_vocaset.py` / `stage1_BIWI.py`, with the released state-dict names.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>

#include "codetalker/nn/transformer.h"

namespace codetalker {

enum class Variant { Vocaset, BIWI };

struct VQConfig {
  Variant variant = Variant::Vocaset;  // BIWI adds the pre/post linears and drops the output bias
  int64_t in_dim = 15069;              // V*3
  int64_t hidden_size = 1024;          // D
  int64_t num_hidden_layers = 6;
  int64_t num_attention_heads = 8;
  int64_t intermediate_size = 1536;
  int64_t quant_factor = 0;  // temporal window P = 2^quant_factor
  int64_t face_quan_num = 16;  // H
  int64_t n_embed = 256;       // N
  int64_t zquant_dim = 64;     // C
  double neg = 0.2;            // LeakyReLU slope
  bool in_affine = false;      // INaffine
  bool instance_norm = true;   // false = Table 2's "w/o IN" ablation
  double dropout = 0.1;        // positional-encoding dropout
};

// Quantizer output.
struct Quantized {
  torch::Tensor z_q;         // (B, C, T*H), straight-through
  torch::Tensor loss;        // 0.25·mean((sg(z_q)−z)²) + mean((z_q−sg(z))²)
  torch::Tensor perplexity;  // exp(−Σ p log(p+1e−10)) over the batch's code histogram
  torch::Tensor indices;     // (B*T*H, 1) int64, row (b, t, h)
};

class VectorQuantizerImpl : public torch::nn::Module {
 public:
  VectorQuantizerImpl(int64_t n_embed, int64_t dim, double beta = 0.25);
  Quantized forward(const torch::Tensor& z);  // z: (B, L, C)
  // Codebook rows for indices (any shape) → (..., C).
  torch::Tensor lookup(const torch::Tensor& indices);
  torch::nn::Embedding embedding{nullptr};
  double beta;
};
TORCH_MODULE(VectorQuantizer);

class VQEncoderImpl : public torch::nn::Module {
 public:
  explicit VQEncoderImpl(const VQConfig& c);
  torch::Tensor forward(const torch::Tensor& x);  // (B,T,V*3) offsets → (B, T', H*C or D)

 private:
  VQConfig c_;
  torch::nn::Sequential vertice_mapping{nullptr};
  torch::nn::ModuleList squasher{nullptr};
  std::vector<torch::nn::Sequential> squasher_blocks_;
  nn::Transformer encoder_transformer{nullptr};
  nn::PositionalEncoding encoder_pos_embedding{nullptr};
  torch::nn::Linear linear_embedding{nullptr}, linear_embedding_post{nullptr};
};
TORCH_MODULE(VQEncoder);

class VQDecoderImpl : public torch::nn::Module {
 public:
  explicit VQDecoderImpl(const VQConfig& c);
  torch::Tensor forward(const torch::Tensor& x);  // (B, H*C, T') → (B, T, V*3) offsets

  // Parts, for the incremental inference engine (src/infer).
  const std::vector<torch::nn::Sequential>& expander_blocks() const { return expander_blocks_; }
  const nn::Transformer& transformer() const { return decoder_transformer; }
  const nn::PositionalEncoding& pos_embedding() const { return decoder_pos_embedding; }
  const torch::nn::Linear& embedding() const { return linear_embedding; }
  const torch::nn::Linear& embedding_pre() const { return linear_embedding_pre; }  // BIWI only
  const torch::nn::Linear& output() const { return vertice_map_reverse; }
  const VQConfig& config() const { return c_; }

 private:
  VQConfig c_;
  torch::nn::ModuleList expander{nullptr};
  std::vector<torch::nn::Sequential> expander_blocks_;
  nn::Transformer decoder_transformer{nullptr};
  nn::PositionalEncoding decoder_pos_embedding{nullptr};
  torch::nn::Linear linear_embedding{nullptr}, linear_embedding_pre{nullptr};
  torch::nn::Linear vertice_map_reverse{nullptr};
};
TORCH_MODULE(VQDecoder);

struct VQOutput {
  torch::Tensor recon;  // (B, T, V*3), template added
  Quantized quant;
  torch::Tensor z;      // (B, T*H, C) quantizer input
};

class VQAutoEncoderImpl : public torch::nn::Module {
 public:
  explicit VQAutoEncoderImpl(const VQConfig& c);
  // x: (B,T,V*3) offsets from the template → quantized codes.
  Quantized encode(const torch::Tensor& x, torch::Tensor* z_out = nullptr);
  // Codes (B, C, T*H) → offsets from the template (B, T, V*3).
  torch::Tensor decode(const torch::Tensor& quant);
  // Codes from indices (B, T, H) int64 → (B, C, T*H).
  torch::Tensor codes_from_indices(const torch::Tensor& indices);
  // vertices (B,T,V*3), template (B,V*3).
  VQOutput forward(const torch::Tensor& vertices, const torch::Tensor& tmpl);
  const VQConfig& config() const { return c_; }

  VQEncoder encoder{nullptr};
  VQDecoder decoder{nullptr};
  VectorQuantizer quantize{nullptr};

 private:
  VQConfig c_;
};
TORCH_MODULE(VQAutoEncoder);

}  // namespace codetalker
