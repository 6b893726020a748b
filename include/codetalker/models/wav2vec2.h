// wav2vec 2.0 speech encoder with Hugging Face's module names (transformers
// 4.6.1 `Wav2Vec2Model`) and CodeTalker's modified forward (its models/wav2vec.py): the
// 50 Hz conv features are interpolated to 30 fps (VOCASET) or cut to an even
// length (BIWI) before the feature projection.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>

#include <string>
#include <vector>

#include "codetalker/models/state_dict.h"

namespace codetalker {

// The fields of a Hugging Face config.json that the architecture uses. The
// defaults are facebook/wav2vec2-base-960h.
struct Wav2Vec2Config {
  std::vector<int64_t> conv_dim = std::vector<int64_t>(7, 512);
  std::vector<int64_t> conv_kernel = {10, 3, 3, 3, 3, 2, 2};
  std::vector<int64_t> conv_stride = {5, 2, 2, 2, 2, 2, 2};
  bool conv_bias = false;
  std::string feat_extract_norm = "group";  // "group" (GN after conv 0) or "layer" (LN after each)
  std::string feat_extract_activation = "gelu";
  bool do_stable_layer_norm = false;        // pre-norm encoder (large models)
  int64_t hidden_size = 768;
  int64_t num_hidden_layers = 12;
  int64_t num_attention_heads = 12;
  int64_t intermediate_size = 3072;
  std::string hidden_act = "gelu";
  int64_t num_conv_pos_embeddings = 128;
  int64_t num_conv_pos_embedding_groups = 16;
  double layer_norm_eps = 1e-5;
  double hidden_dropout = 0.1, attention_dropout = 0.1, activation_dropout = 0.1, feat_proj_dropout = 0.1;
  double layerdrop = 0.1;
  bool apply_spec_augment = true;
  double mask_time_prob = 0.05;
  int64_t mask_time_length = 10;
  double mask_feature_prob = 0.0;
  int64_t mask_feature_length = 10;

  static Wav2Vec2Config from_json_file(const std::string& path);   // config.json; errors name the field
  static Wav2Vec2Config from_json_text(const std::string& text, const std::string& name);
  void validate(const std::string& source) const;
  // Every dropout probability (incl. LayerDrop; SpecAugment off at 0) set to p.
  void set_all_dropout(double p);
  int64_t receptive_field() const;              // samples needed for one 50 Hz frame (400 for base)
  int64_t conv_frames(int64_t samples) const;   // 50 Hz frames from the conv stack
};

enum class AudioMode { Vocaset, BIWI };

struct Wav2Vec2Outputs {
  torch::Tensor conv_features;     // (B, conv_dim[-1], T50)
  torch::Tensor projection_in;     // (B, T', conv_dim[-1]) after interpolation / cut
  torch::Tensor projection_out;    // (B, T', hidden)
  torch::Tensor last_hidden_state; // (B, T', hidden)
};

class Wav2Vec2ModelImpl : public torch::nn::Module {
 public:
  explicit Wav2Vec2ModelImpl(Wav2Vec2Config c);
  // audio (B, L) normalised 16 kHz; frame_num > 0: the motion frame count in
  // training (VOCASET interpolates to it, BIWI cuts to 2·frame_num).
  Wav2Vec2Outputs forward(const torch::Tensor& audio, AudioMode mode, int64_t frame_num = 0);
  torch::Tensor conv_features(const torch::Tensor& audio);
  // Stops gradients into the conv feature extractor (stage II freezes it).
  void freeze_feature_extractor();
  const Wav2Vec2Config& config() const { return c_; }
  // The positional conv's kernel, weight norm applied (what forward() derives at every call).
  torch::Tensor positional_kernel() const;

  torch::Tensor masked_spec_embed;

 private:
  friend class Wav2Vec2Stream;  // the incremental encoder (wav2vec2_stream.h) runs these layers
  struct ConvLayer {
    torch::nn::Conv1d conv{nullptr};
    torch::nn::GroupNorm group_norm{nullptr};
    torch::nn::LayerNorm layer_norm{nullptr};
  };
  struct EncoderLayer {
    torch::nn::Linear q{nullptr}, k{nullptr}, v{nullptr}, out{nullptr};
    torch::nn::LayerNorm norm{nullptr}, final_norm{nullptr};
    torch::nn::Linear ff_in{nullptr}, ff_out{nullptr};
  };
  // One transformer layer over h (B, T, H). With past_k/past_v (B, P, H): the keys/values of P
  // earlier rows the queries also attend to (streaming); *k_out/*v_out get h's own keys/values.
  torch::Tensor encoder_layer(EncoderLayer& l, torch::Tensor h, const torch::Tensor& past_k = {},
                              const torch::Tensor& past_v = {}, torch::Tensor* k_out = nullptr,
                              torch::Tensor* v_out = nullptr);
  // Positional conv embedding of h (B, T, H) with kernel w: `pad` zero rows either side and,
  // for an even kernel with pad > 0, the last output dropped (the model's "same" output); a
  // window that already holds its neighbours (K/2 rows before, K-1-K/2 after) uses pad 0.
  torch::Tensor positional(const torch::Tensor& h, const torch::Tensor& w, int64_t pad) const;
  torch::Tensor spec_augment(torch::Tensor h);
  torch::Tensor activation(const torch::Tensor& x, const std::string& kind) const;
  // Conv layer i of the feature extractor over h (B, C, L): conv, its norm, activation.
  torch::Tensor conv_block(size_t i, const torch::Tensor& h);

  Wav2Vec2Config c_;
  std::vector<ConvLayer> conv_layers_;
  torch::nn::LayerNorm proj_norm_{nullptr};
  torch::nn::Linear projection_{nullptr};
  torch::Tensor pos_weight_g_, pos_weight_v_, pos_bias_;
  torch::nn::LayerNorm encoder_norm_{nullptr};
  std::vector<EncoderLayer> layers_;
};
TORCH_MODULE(Wav2Vec2Model);

// Positional-conv weight norm: w = g · v / ‖v‖ with the norm over dims (0, 1) per kernel tap.
torch::Tensor weight_norm_dim2(const torch::Tensor& g, const torch::Tensor& v);

// F.interpolate(mode='linear', align_corners=True) of (B, T, C) features from 50 Hz
// to `out_len` frames; out_len ≤ 0 → int(T/50*30) evaluated in double precision.
torch::Tensor interpolate_50_to_30(const torch::Tensor& features, int64_t out_len = 0);
int64_t frames_30fps(int64_t frames50);

// Hugging Face key spellings → ours ("wav2vec2." prefix of ForCTC files dropped
// with lm_head.*, parametrizations.weight.original0/1 → weight_g/weight_v).
NamedArrays canonical_wav2vec2_keys(const NamedArrays& arrays);
// Loads the keys under `prefix` ("" for a Hugging Face folder, "audio_encoder." for a
// stage-II checkpoint) with strict checks (masked_spec_embed may be absent).
void load_wav2vec2_weights(Wav2Vec2Model& m, const NamedArrays& arrays, const std::string& source,
                           const std::string& prefix = "");

// The speech encoder as CodeTalker uses it: the architecture from
// `folder/config.json` (built-in base-960h when `folder` is empty); weights from
// the stage-II checkpoint's `audio_encoder.*` when `stage2_checkpoint` is given,
// else from the folder's model.safetensors or pytorch_model.bin.
Wav2Vec2Model load_wav2vec2(const std::string& folder, const std::string& stage2_checkpoint = "");
// Weights of a Hugging Face folder (model.safetensors preferred over pytorch_model.bin).
NamedArrays read_hf_weights(const std::string& folder);

}  // namespace codetalker
