#include "codetalker/models/wav2vec2.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <numeric>
#include <random>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/safetensors.h"
#include "codetalker/models/state_dict.h"

namespace codetalker {

namespace tnn = torch::nn;
using json = nlohmann::json;

// ---------------------------------------------------------------- config

Wav2Vec2Config Wav2Vec2Config::from_json_file(const std::string& path) {
  auto bytes = io::read_file(path, 1 << 22);
  return from_json_text(std::string(bytes.begin(), bytes.end()), path);
}

Wav2Vec2Config Wav2Vec2Config::from_json_text(const std::string& text, const std::string& name) {
  json j;
  try {
    j = json::parse(text);
  } catch (const std::exception& e) {
    throw FormatError(name, std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object()) throw FormatError(name, "config.json must hold a JSON object");
  Wav2Vec2Config c;
  auto field = [&](const char* key, auto& out) {
    if (!j.contains(key) || j[key].is_null()) return;
    try {
      j[key].get_to(out);
    } catch (const std::exception&) {
      throw FormatError(name, std::string("field '") + key + "' has the wrong type (" + j[key].dump() + ")");
    }
  };
  field("conv_dim", c.conv_dim);
  field("conv_kernel", c.conv_kernel);
  field("conv_stride", c.conv_stride);
  field("conv_bias", c.conv_bias);
  field("feat_extract_norm", c.feat_extract_norm);
  field("feat_extract_activation", c.feat_extract_activation);
  field("do_stable_layer_norm", c.do_stable_layer_norm);
  field("hidden_size", c.hidden_size);
  field("num_hidden_layers", c.num_hidden_layers);
  field("num_attention_heads", c.num_attention_heads);
  field("intermediate_size", c.intermediate_size);
  field("hidden_act", c.hidden_act);
  field("num_conv_pos_embeddings", c.num_conv_pos_embeddings);
  field("num_conv_pos_embedding_groups", c.num_conv_pos_embedding_groups);
  field("layer_norm_eps", c.layer_norm_eps);
  field("hidden_dropout", c.hidden_dropout);
  field("attention_dropout", c.attention_dropout);
  field("activation_dropout", c.activation_dropout);
  field("feat_proj_dropout", c.feat_proj_dropout);
  field("layerdrop", c.layerdrop);
  field("apply_spec_augment", c.apply_spec_augment);
  field("mask_time_prob", c.mask_time_prob);
  field("mask_time_length", c.mask_time_length);
  field("mask_feature_prob", c.mask_feature_prob);
  field("mask_feature_length", c.mask_feature_length);
  c.validate(name);
  return c;
}

void Wav2Vec2Config::validate(const std::string& source) const {
  auto bad = [&](const std::string& what) { throw FormatError(source, what); };
  if (conv_dim.empty() || conv_dim.size() != conv_kernel.size() || conv_dim.size() != conv_stride.size())
    bad("conv_dim, conv_kernel and conv_stride must be non-empty and of equal length");
  for (size_t i = 0; i < conv_dim.size(); ++i)
    if (conv_dim[i] <= 0 || conv_kernel[i] <= 0 || conv_stride[i] <= 0 || conv_dim[i] > 65536 || conv_kernel[i] > 4096)
      bad("conv layer " + std::to_string(i) + " has a non-positive or absurd size");
  if (feat_extract_norm != "group" && feat_extract_norm != "layer")
    bad("feat_extract_norm must be \"group\" or \"layer\", got \"" + feat_extract_norm + "\"");
  for (const auto* act : {&hidden_act, &feat_extract_activation})
    if (*act != "gelu" && *act != "relu" && *act != "gelu_new" && *act != "swish" && *act != "silu")
      bad("unsupported activation \"" + *act + "\"");
  if (hidden_size <= 0 || hidden_size > 65536 || num_attention_heads <= 0 || hidden_size % num_attention_heads)
    bad("hidden_size must be a positive multiple of num_attention_heads");
  if (num_hidden_layers < 0 || num_hidden_layers > 256 || intermediate_size <= 0 || intermediate_size > 1 << 20)
    bad("num_hidden_layers / intermediate_size out of range");
  if (num_conv_pos_embeddings <= 0 || num_conv_pos_embedding_groups <= 0 ||
      hidden_size % num_conv_pos_embedding_groups)
    bad("hidden_size must be divisible by num_conv_pos_embedding_groups");
}

void Wav2Vec2Config::set_all_dropout(double p) {
  hidden_dropout = attention_dropout = activation_dropout = feat_proj_dropout = layerdrop = p;
  if (p == 0) apply_spec_augment = false;
}

int64_t Wav2Vec2Config::receptive_field() const {
  int64_t r = 1;
  for (size_t i = conv_kernel.size(); i-- > 0;) r = (r - 1) * conv_stride[i] + conv_kernel[i];
  return r;
}

int64_t Wav2Vec2Config::conv_frames(int64_t n) const {
  for (size_t i = 0; i < conv_kernel.size(); ++i) {
    if (n < conv_kernel[i]) return 0;
    n = (n - conv_kernel[i]) / conv_stride[i] + 1;
  }
  return n;
}

// ---------------------------------------------------------------- helpers

torch::Tensor weight_norm_dim2(const torch::Tensor& g, const torch::Tensor& v) {
  return v * (g / v.pow(2).sum(at::IntArrayRef{0, 1}, true).sqrt());
}

int64_t frames_30fps(int64_t frames50) {
  // int(seq_len * output_fps) with seq_len = T / float(50), in double precision as Python.
  return static_cast<int64_t>(static_cast<double>(frames50) / 50.0 * 30.0);
}

torch::Tensor interpolate_50_to_30(const torch::Tensor& features, int64_t out_len) {
  if (out_len <= 0) out_len = frames_30fps(features.size(1));
  if (out_len <= 0) throw Error("audio too short: " + std::to_string(features.size(1)) + " feature frames give no 30 fps frame");
  namespace F = torch::nn::functional;
  auto x = F::interpolate(features.transpose(1, 2),
                          F::InterpolateFuncOptions().size(std::vector<int64_t>{out_len}).mode(torch::kLinear).align_corners(true));
  return x.transpose(1, 2);
}

// ---------------------------------------------------------------- model

Wav2Vec2ModelImpl::Wav2Vec2ModelImpl(Wav2Vec2Config c) : c_(std::move(c)) {
  c_.validate("wav2vec2 config");
  const int64_t H = c_.hidden_size;
  masked_spec_embed = register_parameter("masked_spec_embed", torch::empty({H}).uniform_());

  auto fe = std::make_shared<tnn::Module>();
  auto convs = fe->register_module("conv_layers", tnn::ModuleList());
  int64_t in = 1;
  for (size_t i = 0; i < c_.conv_dim.size(); ++i) {
    auto layer = std::make_shared<tnn::Module>();
    ConvLayer cl;
    cl.conv = layer->register_module(
        "conv", tnn::Conv1d(tnn::Conv1dOptions(in, c_.conv_dim[i], c_.conv_kernel[i]).stride(c_.conv_stride[i]).bias(c_.conv_bias)));
    if (c_.feat_extract_norm == "group" && i == 0)
      cl.group_norm = layer->register_module(
          "layer_norm", tnn::GroupNorm(tnn::GroupNormOptions(c_.conv_dim[i], c_.conv_dim[i]).affine(true).eps(1e-5)));
    if (c_.feat_extract_norm == "layer")
      cl.layer_norm = layer->register_module(
          "layer_norm", tnn::LayerNorm(tnn::LayerNormOptions({c_.conv_dim[i]}).eps(c_.layer_norm_eps)));
    convs->push_back(layer);
    conv_layers_.push_back(cl);
    in = c_.conv_dim[i];
  }
  register_module("feature_extractor", fe);

  auto fp = std::make_shared<tnn::Module>();
  proj_norm_ = fp->register_module("layer_norm", tnn::LayerNorm(tnn::LayerNormOptions({in}).eps(c_.layer_norm_eps)));
  projection_ = fp->register_module("projection", tnn::Linear(in, H));
  register_module("feature_projection", fp);

  auto enc = std::make_shared<tnn::Module>();
  auto pos = std::make_shared<tnn::Module>();
  auto pconv = std::make_shared<tnn::Module>();
  const int64_t K = c_.num_conv_pos_embeddings, G = c_.num_conv_pos_embedding_groups;
  pos_bias_ = pconv->register_parameter("bias", torch::zeros({H}));
  pos_weight_g_ = pconv->register_parameter("weight_g", torch::ones({1, 1, K}));
  pos_weight_v_ = pconv->register_parameter("weight_v", torch::randn({H, H / G, K}) * 0.02);
  pos->register_module("conv", pconv);
  enc->register_module("pos_conv_embed", pos);
  encoder_norm_ = enc->register_module("layer_norm", tnn::LayerNorm(tnn::LayerNormOptions({H}).eps(c_.layer_norm_eps)));
  auto layers = enc->register_module("layers", tnn::ModuleList());
  for (int64_t i = 0; i < c_.num_hidden_layers; ++i) {
    auto layer = std::make_shared<tnn::Module>();
    auto attn = std::make_shared<tnn::Module>();
    EncoderLayer el;
    el.k = attn->register_module("k_proj", tnn::Linear(H, H));
    el.v = attn->register_module("v_proj", tnn::Linear(H, H));
    el.q = attn->register_module("q_proj", tnn::Linear(H, H));
    el.out = attn->register_module("out_proj", tnn::Linear(H, H));
    layer->register_module("attention", attn);
    el.norm = layer->register_module("layer_norm", tnn::LayerNorm(tnn::LayerNormOptions({H}).eps(c_.layer_norm_eps)));
    auto ff = std::make_shared<tnn::Module>();
    el.ff_in = ff->register_module("intermediate_dense", tnn::Linear(H, c_.intermediate_size));
    el.ff_out = ff->register_module("output_dense", tnn::Linear(c_.intermediate_size, H));
    layer->register_module("feed_forward", ff);
    el.final_norm = layer->register_module("final_layer_norm", tnn::LayerNorm(tnn::LayerNormOptions({H}).eps(c_.layer_norm_eps)));
    layers->push_back(layer);
    layers_.push_back(el);
  }
  register_module("encoder", enc);
}

torch::Tensor Wav2Vec2ModelImpl::activation(const torch::Tensor& x, const std::string& kind) const {
  if (kind == "gelu") return torch::gelu(x);  // exact (erf) form
  if (kind == "gelu_new") return torch::gelu(x, "tanh");
  if (kind == "relu") return torch::relu(x);
  return torch::silu(x);
}

void Wav2Vec2ModelImpl::freeze_feature_extractor() {
  for (auto& cl : conv_layers_)
    for (auto& p : cl.conv->parameters()) p.set_requires_grad(false);
  for (auto& cl : conv_layers_) {
    if (cl.group_norm) for (auto& p : cl.group_norm->parameters()) p.set_requires_grad(false);
    if (cl.layer_norm) for (auto& p : cl.layer_norm->parameters()) p.set_requires_grad(false);
  }
}

torch::Tensor Wav2Vec2ModelImpl::conv_features(const torch::Tensor& audio) {
  if (audio.dim() != 2) throw Error("wav2vec2: audio must be (B, L)");
  if (audio.size(1) < c_.receptive_field())
    throw Error("audio too short: " + std::to_string(audio.size(1)) + " samples, wav2vec2 needs at least " +
                std::to_string(c_.receptive_field()) + " (" + std::to_string(c_.receptive_field() / 16) + " ms at 16 kHz)");
  auto h = audio.unsqueeze(1);
  for (size_t i = 0; i < conv_layers_.size(); ++i) h = conv_block(i, h);
  return h;
}

torch::Tensor Wav2Vec2ModelImpl::conv_block(size_t i, const torch::Tensor& x) {
  auto& cl = conv_layers_[i];
  auto h = cl.conv->forward(x);
  if (cl.group_norm) h = cl.group_norm->forward(h);
  if (cl.layer_norm) h = cl.layer_norm->forward(h.transpose(-2, -1)).transpose(-2, -1);
  return activation(h, c_.feat_extract_activation);
}

namespace {

// Training-time draws (SpecAugment masks, LayerDrop) from a generator seeded by LibTorch's
// default one: they follow torch::manual_seed, so training is reproducible and, seeded per
// sample (train/sampler.h), the same whichever data-parallel rank runs the sample.
std::mt19937_64 torch_seeded_rng() {
  at::Generator gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  return std::mt19937_64(gen.get<at::CPUGeneratorImpl>()->random64());
}

}  // namespace

torch::Tensor Wav2Vec2ModelImpl::spec_augment(torch::Tensor h) {
  // SpecAugment time masking as transformers 4.6.1 _compute_mask_indices(min_masks=2).
  const int64_t B = h.size(0), T = h.size(1);
  std::mt19937_64 rng = torch_seeded_rng();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto mask = torch::zeros({B, T}, torch::kBool);
  const int64_t len = c_.mask_time_length;
  int64_t num = static_cast<int64_t>(c_.mask_time_prob * static_cast<double>(T) / static_cast<double>(len) + u(rng));
  num = std::max<int64_t>(2, num);
  for (int64_t b = 0; b < B; ++b) {
    int64_t min_len = len;
    if (T - min_len <= num) min_len = T - num - 1;
    const int64_t range = T - min_len;
    if (range <= 0 || num > range) continue;
    std::vector<int64_t> starts(static_cast<size_t>(range));
    std::iota(starts.begin(), starts.end(), 0);
    std::shuffle(starts.begin(), starts.end(), rng);
    for (int64_t k = 0; k < num; ++k)
      for (int64_t o = 0; o < len; ++o)
        if (starts[k] + o < T) mask[b][starts[k] + o] = true;
  }
  auto m = mask.unsqueeze(-1).to(h.device());
  return torch::where(m, masked_spec_embed.to(h.dtype()).expand_as(h), h);
}

torch::Tensor Wav2Vec2ModelImpl::encoder_layer(EncoderLayer& l, torch::Tensor h, const torch::Tensor& past_k,
                                               const torch::Tensor& past_v, torch::Tensor* k_out, torch::Tensor* v_out) {
  const int64_t B = h.size(0), T = h.size(1), H = c_.hidden_size, nh = c_.num_attention_heads, hd = H / nh;
  const bool train = is_training();
  auto attend = [&](const torch::Tensor& x) {
    auto q = (l.q->forward(x) * std::pow(static_cast<double>(hd), -0.5)).view({B, T, nh, hd}).transpose(1, 2);
    auto kx = l.k->forward(x), vx = l.v->forward(x);
    if (k_out) *k_out = kx;
    if (v_out) *v_out = vx;
    if (past_k.defined() && past_k.size(1) > 0) {
      kx = torch::cat({past_k, kx}, 1);
      vx = torch::cat({past_v, vx}, 1);
    }
    const int64_t S = kx.size(1);
    auto k = kx.view({B, S, nh, hd}).transpose(1, 2);
    auto v = vx.view({B, S, nh, hd}).transpose(1, 2);
    auto w = torch::softmax(torch::matmul(q, k.transpose(-1, -2)), -1);
    w = torch::dropout(w, c_.attention_dropout, train);
    auto o = torch::matmul(w, v).transpose(1, 2).reshape({B, T, H});
    return torch::dropout(l.out->forward(o), c_.hidden_dropout, train);
  };
  auto feed_forward = [&](const torch::Tensor& x) {
    auto y = torch::dropout(activation(l.ff_in->forward(x), c_.hidden_act), c_.activation_dropout, train);
    return torch::dropout(l.ff_out->forward(y), c_.hidden_dropout, train);
  };
  if (c_.do_stable_layer_norm) {  // pre-norm
    h = h + attend(l.norm->forward(h));
    return h + feed_forward(l.final_norm->forward(h));
  }
  h = l.norm->forward(h + attend(h));  // post-norm (base models)
  return l.final_norm->forward(h + feed_forward(h));
}

torch::Tensor Wav2Vec2ModelImpl::positional_kernel() const { return weight_norm_dim2(pos_weight_g_, pos_weight_v_); }

torch::Tensor Wav2Vec2ModelImpl::positional(const torch::Tensor& h, const torch::Tensor& w, int64_t pad) const {
  // Grouped conv, GELU; "same" padding minus the last step for even K.
  const int64_t K = c_.num_conv_pos_embeddings;
  auto pos = torch::conv1d(h.transpose(1, 2), w, pos_bias_, 1, pad, 1, c_.num_conv_pos_embedding_groups);
  if (pad > 0 && K % 2 == 0) pos = pos.slice(2, 0, pos.size(2) - 1);
  return activation(pos, c_.feat_extract_activation).transpose(1, 2);
}

Wav2Vec2Outputs Wav2Vec2ModelImpl::forward(const torch::Tensor& audio, AudioMode mode, int64_t frame_num) {
  Wav2Vec2Outputs out;
  out.conv_features = conv_features(audio);
  auto h = out.conv_features.transpose(1, 2);
  if (mode == AudioMode::BIWI) {
    if (h.size(1) % 2 != 0) h = h.slice(1, 0, h.size(1) - 1);
    if (frame_num > 0 && h.size(1) > frame_num * 2) h = h.slice(1, 0, frame_num * 2);
    if (h.size(1) == 0) throw Error("audio too short: no BIWI frame (needs 2 feature frames)");
  } else {
    h = interpolate_50_to_30(h, frame_num);
  }
  out.projection_in = h;
  const bool train = is_training();
  h = torch::dropout(projection_->forward(proj_norm_->forward(h)), c_.feat_proj_dropout, train);
  if (train && c_.apply_spec_augment && c_.mask_time_prob > 0) h = spec_augment(h);
  out.projection_out = h;

  h = h + positional(h, positional_kernel(), c_.num_conv_pos_embeddings / 2);
  if (!c_.do_stable_layer_norm) h = encoder_norm_->forward(h);
  h = torch::dropout(h, c_.hidden_dropout, train);
  std::mt19937_64 rng = train && c_.layerdrop > 0 ? torch_seeded_rng() : std::mt19937_64();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (auto& l : layers_) {
    if (train && u(rng) < c_.layerdrop) continue;  // LayerDrop
    h = encoder_layer(l, h);
  }
  if (c_.do_stable_layer_norm) h = encoder_norm_->forward(h);
  out.last_hidden_state = h;
  return out;
}

}  // namespace codetalker

namespace codetalker {

NamedArrays canonical_wav2vec2_keys(const NamedArrays& arrays) {
  // Wav2Vec2ForCTC files prefix the encoder with "wav2vec2." and add lm_head.*;
  // newer transformers spell the weight norm as parametrizations.weight.original0/1.
  bool prefixed = false;
  for (const auto& kv : arrays) prefixed |= kv.first.rfind("wav2vec2.", 0) == 0;
  NamedArrays out;
  for (const auto& kv : arrays) {
    std::string k = kv.first;
    if (prefixed) {
      if (k.rfind("wav2vec2.", 0) != 0) continue;
      k = k.substr(9);
    }
    const std::string p = "parametrizations.weight.original";
    auto at = k.find(p);
    if (at != std::string::npos) k = k.substr(0, at) + (k.back() == '0' ? "weight_g" : "weight_v");
    out.emplace_back(k, kv.second);
  }
  return out;
}

void load_wav2vec2_weights(Wav2Vec2Model& m, const NamedArrays& arrays, const std::string& source,
                           const std::string& prefix) {
  NamedArrays picked;
  for (const auto& kv : arrays)
    if (kv.first.rfind(prefix, 0) == 0) picked.emplace_back(kv.first.substr(prefix.size()), kv.second);
  LoadOptions opts;
  opts.ignore_prefixes = {"masked_spec_embed"};  // only used by SpecAugment in training
  load_state_dict(*m, canonical_wav2vec2_keys(picked), source, opts);
}

}  // namespace codetalker

namespace codetalker {

NamedArrays read_hf_weights(const std::string& folder) {
  const std::string st = folder + "/model.safetensors", bin = folder + "/pytorch_model.bin";
  if (std::filesystem::exists(st)) return io::read_safetensors(st).tensors;
  if (std::filesystem::exists(bin)) return read_state_dict_file(bin);
  throw FormatError(folder, "no model.safetensors or pytorch_model.bin in the wav2vec2 folder");
}

Wav2Vec2Model load_wav2vec2(const std::string& folder, const std::string& stage2_checkpoint) {
  Wav2Vec2Config c;
  if (!folder.empty()) {
    const std::string cfg = folder + "/config.json";
    if (!std::filesystem::exists(cfg)) throw FormatError(folder, "no config.json in the wav2vec2 folder");
    c = Wav2Vec2Config::from_json_file(cfg);
  }
  Wav2Vec2Model m(c);
  if (!stage2_checkpoint.empty())
    load_wav2vec2_weights(m, read_state_dict_file(stage2_checkpoint), stage2_checkpoint, "audio_encoder.");
  else if (!folder.empty())
    load_wav2vec2_weights(m, read_hf_weights(folder), folder);
  else
    throw Error("wav2vec2: give a Hugging Face folder or a stage-II checkpoint for the weights");
  return m;
}

}  // namespace codetalker
