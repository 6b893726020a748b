#include "codetalker/models/vq_autoencoder.h"

#include <torch/torch.h>

#include "codetalker/io/error.h"

namespace codetalker {

namespace tnn = torch::nn;

// ---------------------------------------------------------------- quantizer

VectorQuantizerImpl::VectorQuantizerImpl(int64_t n_embed, int64_t dim, double beta_) : beta(beta_) {
  embedding = register_module("embedding", tnn::Embedding(n_embed, dim));
  torch::NoGradGuard g;
  embedding->weight.uniform_(-1.0 / n_embed, 1.0 / n_embed);
}

Quantized VectorQuantizerImpl::forward(const torch::Tensor& z) {
  const auto& e = embedding->weight;
  auto zf = z.reshape({-1, e.size(1)});
  auto d = torch::sum(zf.pow(2), 1, true) + torch::sum(e.pow(2), 1) - 2 * torch::matmul(zf, e.t());
  Quantized q;
  q.indices = torch::argmin(d, 1).unsqueeze(1);  // first index on ties, as PyTorch
  auto onehot = torch::zeros({q.indices.size(0), e.size(0)}, z.options()).scatter_(1, q.indices, 1);
  auto zq = torch::matmul(onehot, e).view(z.sizes());
  q.loss = torch::mean((zq.detach() - z).pow(2)) * beta + torch::mean((zq - z.detach()).pow(2));
  zq = z + (zq - z).detach();
  auto p = torch::mean(onehot, 0);
  q.perplexity = torch::exp(-torch::sum(p * torch::log(p + 1e-10)));
  q.z_q = zq.permute({0, 2, 1}).contiguous();
  return q;
}

torch::Tensor VectorQuantizerImpl::lookup(const torch::Tensor& indices) {
  return embedding->forward(indices);
}

// ---------------------------------------------------------------- conv blocks

namespace {

// Conv1d(D,D,5) [+ LeakyReLU + InstanceNorm1d] [+ MaxPool1d(2)], indices as the original's
// nn.Sequential so the conv stays at `.0` with or without the ablations.
tnn::Sequential conv_block(const VQConfig& c, int64_t stride, bool maxpool) {
  const int64_t D = c.hidden_size;
  tnn::Sequential s;
  s->push_back(tnn::Conv1d(tnn::Conv1dOptions(D, D, 5).stride(stride).padding(2).padding_mode(torch::kReplicate)));
  s->push_back(tnn::LeakyReLU(tnn::LeakyReLUOptions().negative_slope(c.neg)));
  if (c.instance_norm) s->push_back(tnn::InstanceNorm1d(tnn::InstanceNorm1dOptions(D).affine(c.in_affine)));
  if (maxpool) s->push_back(tnn::MaxPool1d(2));
  return s;
}

tnn::Sequential upconv_block(const VQConfig& c) {
  const int64_t D = c.hidden_size;
  tnn::Sequential s;
  s->push_back(tnn::ConvTranspose1d(tnn::ConvTranspose1dOptions(D, D, 5).stride(2).padding(2).output_padding(1)));
  s->push_back(tnn::LeakyReLU(tnn::LeakyReLUOptions().negative_slope(c.neg)));
  if (c.instance_norm) s->push_back(tnn::InstanceNorm1d(tnn::InstanceNorm1dOptions(D).affine(c.in_affine)));
  return s;
}

void check_config(const VQConfig& c) {
  if (c.in_dim <= 0 || c.in_dim % 3) throw Error("stage I: in_dim must be a positive multiple of 3 (V*3), got " + std::to_string(c.in_dim));
  if (c.hidden_size <= 0 || c.num_attention_heads <= 0 || c.hidden_size % c.num_attention_heads)
    throw Error("stage I: hidden_size must be divisible by num_attention_heads");
  if (c.quant_factor < 0 || c.quant_factor > 8) throw Error("stage I: quant_factor must be in 0..8");
  if (c.variant == Variant::Vocaset && c.face_quan_num * c.zquant_dim != c.hidden_size)
    throw Error("stage I (vocaset): face_quan_num * zquant_dim must equal hidden_size (" +
                std::to_string(c.face_quan_num) + " * " + std::to_string(c.zquant_dim) + " != " +
                std::to_string(c.hidden_size) + ")");
}

}  // namespace

// ---------------------------------------------------------------- encoder

VQEncoderImpl::VQEncoderImpl(const VQConfig& c) : c_(c) {
  const int64_t D = c.hidden_size;
  vertice_mapping = register_module("vertice_mapping", tnn::Sequential(tnn::Linear(c.in_dim, D),
                                                                         tnn::LeakyReLU(tnn::LeakyReLUOptions().negative_slope(c.neg))));
  squasher_blocks_.push_back(conv_block(c, c.quant_factor == 0 ? 1 : 2, false));
  for (int64_t i = 1; i < c.quant_factor; ++i) squasher_blocks_.push_back(conv_block(c, 1, true));
  squasher = tnn::ModuleList();
  for (auto& b : squasher_blocks_) squasher->push_back(b);
  register_module("squasher", squasher);
  encoder_transformer = register_module("encoder_transformer",
                                        nn::Transformer(D, c.num_hidden_layers, c.num_attention_heads, c.intermediate_size));
  encoder_pos_embedding = register_module("encoder_pos_embedding", nn::PositionalEncoding(D, c.dropout));
  // LinearEmbedding wraps its Linear as `.net`.
  auto lin = std::make_shared<tnn::Module>();
  linear_embedding = lin->register_module("net", tnn::Linear(D, D));
  register_module("encoder_linear_embedding", lin);
  if (c.variant == Variant::BIWI) {
    auto post = std::make_shared<tnn::Module>();
    linear_embedding_post = post->register_module("net", tnn::Linear(D, c.face_quan_num * c.zquant_dim));
    register_module("encoder_linear_embedding_post", post);
  }
}

torch::Tensor VQEncoderImpl::forward(const torch::Tensor& x) {
  auto h = vertice_mapping->forward(x);
  h = h.permute({0, 2, 1});
  for (auto& b : squasher_blocks_) h = b->forward(h);
  h = h.permute({0, 2, 1});
  h = linear_embedding->forward(h);
  h = encoder_pos_embedding->forward(h);
  h = encoder_transformer->forward(h);
  if (linear_embedding_post) h = linear_embedding_post->forward(h);
  return h;
}

// ---------------------------------------------------------------- decoder

VQDecoderImpl::VQDecoderImpl(const VQConfig& c) : c_(c) {
  const int64_t D = c.hidden_size;
  expander = tnn::ModuleList();
  if (c.quant_factor == 0) {
    expander_blocks_.push_back(conv_block(c, 1, false));
  } else {
    expander_blocks_.push_back(upconv_block(c));
    for (int64_t i = 1; i < c.quant_factor; ++i) expander_blocks_.push_back(conv_block(c, 1, false));
  }
  for (auto& b : expander_blocks_) expander->push_back(b);
  register_module("expander", expander);
  decoder_transformer = register_module("decoder_transformer",
                                        nn::Transformer(D, c.num_hidden_layers, c.num_attention_heads, c.intermediate_size));
  decoder_pos_embedding = register_module("decoder_pos_embedding", nn::PositionalEncoding(D, c.dropout));
  auto lin = std::make_shared<tnn::Module>();
  linear_embedding = lin->register_module("net", tnn::Linear(D, D));
  register_module("decoder_linear_embedding", lin);
  if (c.variant == Variant::BIWI) {
    auto pre = std::make_shared<tnn::Module>();
    linear_embedding_pre = pre->register_module("net", tnn::Linear(c.face_quan_num * c.zquant_dim, D));
    register_module("decoder_linear_embedding_pre", pre);
  }
  vertice_map_reverse = register_module(
      "vertice_map_reverse", tnn::Linear(tnn::LinearOptions(D, c.in_dim).bias(c.variant == Variant::Vocaset)));
}

torch::Tensor VQDecoderImpl::forward(const torch::Tensor& x) {
  auto h = x;
  if (linear_embedding_pre) h = linear_embedding_pre->forward(h.permute({0, 2, 1})).permute({0, 2, 1});
  for (size_t i = 0; i < expander_blocks_.size(); ++i) {
    h = expander_blocks_[i]->forward(h);
    if (i > 0) h = h.repeat_interleave(2, 2);
  }
  h = linear_embedding->forward(h.permute({0, 2, 1}));
  h = decoder_pos_embedding->forward(h);
  h = decoder_transformer->forward(h);
  return vertice_map_reverse->forward(h);
}

// ---------------------------------------------------------------- autoencoder

VQAutoEncoderImpl::VQAutoEncoderImpl(const VQConfig& c) : c_(c) {
  check_config(c);
  encoder = register_module("encoder", VQEncoder(c));
  decoder = register_module("decoder", VQDecoder(c));
  quantize = register_module("quantize", VectorQuantizer(c.n_embed, c.zquant_dim, 0.25));
}

Quantized VQAutoEncoderImpl::encode(const torch::Tensor& x, torch::Tensor* z_out) {
  auto h = encoder->forward(x);
  // Frame-major regrouping: (B, T, H*C) → (B, T*H, C).
  auto z = h.reshape({x.size(0), -1, c_.zquant_dim});
  if (z_out) *z_out = z;
  return quantize->forward(z);
}

torch::Tensor VQAutoEncoderImpl::decode(const torch::Tensor& quant) {
  const int64_t B = quant.size(0);
  auto q = quant.permute({0, 2, 1}).reshape({B, -1, c_.face_quan_num * c_.zquant_dim});
  return decoder->forward(q.permute({0, 2, 1}).contiguous());
}

torch::Tensor VQAutoEncoderImpl::codes_from_indices(const torch::Tensor& indices) {
  const int64_t B = indices.size(0);
  auto e = quantize->lookup(indices.reshape({B, -1}));  // (B, T*H, C)
  return e.permute({0, 2, 1}).contiguous();
}

VQOutput VQAutoEncoderImpl::forward(const torch::Tensor& vertices, const torch::Tensor& tmpl) {
  auto t = tmpl.unsqueeze(1);
  VQOutput out;
  out.quant = encode(vertices - t, &out.z);
  out.recon = decode(out.quant.z_q) + t;
  return out;
}

}  // namespace codetalker
