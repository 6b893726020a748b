// Stage II of CodeTalker: wav2vec2 speech features drive a causal
// cross-modal transformer decoder, conditioned on a speaking style, that
// predicts stage-I code features; the frozen stage-I quantizer and decoder turn
// them into vertices. Names follow the released `models/stage2.py`.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>

#include <functional>
#include <optional>
#include <string>

#include "codetalker/models/vq_autoencoder.h"
#include "codetalker/models/wav2vec2.h"

namespace codetalker {

struct CodeTalkerConfig {
  Variant dataset = Variant::Vocaset;  // vocaset: frame i sees audio step i; BIWI: steps 2i, 2i+1
  int64_t feature_dim = 1024;          // F
  int64_t vertice_dim = 15069;         // V*3
  int64_t period = 30;                 // PPE / bias period
  int64_t num_layers = 6;
  int64_t n_head = 4;
  int64_t n_subjects = 8;              // learnable style embeddings = training subjects
  double dropout = 0.1;                // PPE and decoder-layer dropout
  VQConfig vq;                         // the frozen stage-I model
  Wav2Vec2Config wav2vec2;
};

// Sinusoids at position k mod period, as the buffer (1, period*(max_len//period+1), F).
torch::Tensor periodic_positional_table(int64_t d, int64_t period, int64_t max_len = 600);

// Self-attention bias (n_head, T, T): 0 / −inf causal mask plus slope_h·(−floor((i−j)/period))
// for j ≤ i, slopes 2^(−8(h+1)/n) for a power-of-two n (0.25, 0.0625, … for 4 heads). Any T.
// row0 > 0: only rows row0..T−1 (n_head, T−row0, T), as the full mask holds them (incremental decoding).
torch::Tensor biased_causal_mask(int64_t n_head, int64_t T, int64_t period, int64_t row0 = 0);
// Cross-attention mask (T, S), true = blocked: VOCASET frame i sees audio step i, BIWI 2i and 2i+1.
// row0 > 0: only rows row0..T−1.
torch::Tensor alignment_mask(Variant dataset, int64_t T, int64_t S, int64_t row0 = 0);

// Projected keys and values (B, heads, S, hd) of an attention's key/value rows.
struct AttentionKV {
  torch::Tensor k, v;
};

// PyTorch nn.MultiheadAttention (batch_first, packed in_proj, float/bool masks).
class MultiheadAttentionImpl : public torch::nn::Module {
 public:
  MultiheadAttentionImpl(int64_t dim, int64_t heads, double dropout);
  // mask: (T,S) or (heads,T,S) float (added) or bool (true = blocked).
  torch::Tensor forward(const torch::Tensor& q, const torch::Tensor& kv, const torch::Tensor& mask);
  // forward() in two parts, for key/value caches: project_kv(kv), then attend(q, keys/values, mask).
  AttentionKV project_kv(const torch::Tensor& kv);
  torch::Tensor attend(const torch::Tensor& q, const AttentionKV& kv, const torch::Tensor& mask);
  torch::Tensor in_proj_weight, in_proj_bias;
  torch::nn::Linear out_proj{nullptr};
  int64_t heads;
  double dropout;
};
TORCH_MODULE(MultiheadAttention);

// Incremental decoding state of one decoder layer: the self-attention keys/values of the rows
// decoded so far and the memory's keys/values (projected once).
struct DecoderLayerCache {
  AttentionKV self, memory;  // self: buffers with room to grow, rows [0, rows) in use
  int64_t rows = 0;
};

// nn.TransformerDecoderLayer(batch_first=True): post-norm, ReLU FFN.
class DecoderLayerImpl : public torch::nn::Module {
 public:
  DecoderLayerImpl(int64_t dim, int64_t heads, int64_t ffn, double dropout);
  // With a cache, x holds the new rows only: they attend to the cached rows and themselves
  // (tgt_mask: the mask rows of the new rows over all rows), and their keys/values are appended.
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& memory, const torch::Tensor& tgt_mask,
                        const torch::Tensor& memory_mask, DecoderLayerCache* cache = nullptr);
  MultiheadAttention self_attn{nullptr}, multihead_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr};
  double dropout;
};
TORCH_MODULE(DecoderLayer);

// ---- parts every stage-II decoder shares (CodeTalker here, the CE variant in codetalker_ce.h)

// Throws Error when F is not divisible by n_head, period ≤ 0 or vertice_dim ≠ the stage-I in_dim.
void check_stage2_config(const CodeTalkerConfig& c);
// Registers "PPE" (buffer pe (1, p·(600//p+1), F) + dropout) and "transformer_decoder" (layers.N)
// on `owner`, in that order, as the released stage2.py.
void register_cross_modal_parts(torch::nn::Module& owner, const CodeTalkerConfig& c, torch::Tensor* ppe,
                                torch::nn::Dropout* ppe_dropout, std::vector<DecoderLayer>* layers);
// Registers "learnable_style_emb" (n_subjects, F) and the frozen "autoencoder" (no gradients).
void register_style_and_frozen_stage1(torch::nn::Module& owner, const CodeTalkerConfig& c,
                                      torch::nn::Embedding* style, VQAutoEncoder* autoencoder);
// x (1, T, F) + pe[(row0 + k) mod period] for row k (no dropout): the PPE for any length.
torch::Tensor add_periodic_positions(const torch::Tensor& x, const torch::Tensor& ppe, int64_t period,
                                     int64_t row0 = 0);
// The decoder layers over a whole sequence (1, T, F) with the biased causal and alignment masks.
torch::Tensor run_cross_modal_decoder(const std::vector<DecoderLayer>& layers, const CodeTalkerConfig& c,
                                      const torch::Tensor& inputs, const torch::Tensor& memory);
// Decoder memory (1, S, F) = map(encoder(audio)); *frames = the motion frames it covers.
torch::Tensor speech_memory(Wav2Vec2Model& encoder, torch::nn::Linear& map, Variant dataset,
                            const torch::Tensor& audio, int64_t frame_num, int64_t* frames);
// Frames predict() produces for `samples` of 16 kHz audio (0 if too short).
int64_t stage2_frames_for_samples(const CodeTalkerConfig& c, int64_t samples);
// Training: BIWI audio shorter than the motion cuts the motion (*vertices) to it, as the original;
// returns the frame count (Error when none is left).
int64_t align_motion_to_memory(Variant dataset, const torch::Tensor& memory, torch::Tensor* vertices);

// The template (any shape with V*3 values) as (1, 1, V*3); Error naming both vertex counts otherwise.
torch::Tensor checked_template(const CodeTalkerConfig& c, const torch::Tensor& tmpl);

struct Style;
// weight·e(a) + (1−weight)·e(b) from the style table, (1, 1, F); indices checked.
torch::Tensor style_from_table(const torch::nn::Embedding& table, const Style& s);

struct StageIILosses {
  double loss = 0, loss_motion = 0, loss_reg = 0;
  int64_t frames_used = 0;
};

// Style = weight·e(a) + (1−weight)·e(b) (weight 1: one subject).
struct Style {
  int64_t condition = 0;
  std::optional<int64_t> condition2;
  double weight = 1.0;
};

struct PredictTrace {  // intermediate values of predict(), for parity checks
  torch::Tensor audio_features;  // audio_feature_map output (1, S, F)
  torch::Tensor feat_out;        // (1, T*H, C)
  torch::Tensor indices;         // (T*H, 1)
  torch::Tensor step_frames;     // (T, V*3) the frame fed back at each step (no template)
};

class CodeTalkerImpl : public torch::nn::Module {
 public:
  explicit CodeTalkerImpl(const CodeTalkerConfig& c);

  // Teacher-forced loss (training): audio (1, L) normalised, template (1, V*3), vertices (1, T, V*3).
  // `condition` = index of the sample's subject in train_subjects.
  // own_frames > 0 (scheduled sampling; 0 = the released teacher forcing): each previous-frame
  // input is, with that probability, the frame the model fed back in a no-gradient predict()-style
  // run on the same speech instead of the true one.
  torch::Tensor loss(const torch::Tensor& audio, const torch::Tensor& tmpl, torch::Tensor vertices, int64_t condition,
                     double motion_weight, double reg_weight, StageIILosses* report, double own_frames = 0.0);

  // The released predict() exactly: (T, V*3) with the template added.
  // `on_frame(done, total)` is called after each autoregressive step.
  torch::Tensor predict(const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& style,
                        PredictTrace* trace = nullptr,
                        const std::function<void(int64_t, int64_t)>& on_frame = {});

  // Frames predict() will produce for `samples` of 16 kHz audio (0 if too short).
  int64_t frames_for_samples(int64_t samples) const;
  torch::Tensor style_embedding(const Style& s);  // (1, 1, F)
  torch::Tensor decode_step(const torch::Tensor& inputs, const torch::Tensor& memory);  // decoder + feat_map
  const CodeTalkerConfig& config() const { return c_; }
  const std::vector<DecoderLayer>& decoder_layers() const { return layers_; }
  // Decoder memory (1, S, F) = audio_feature_map(wav2vec2(audio)); *frames = T.
  torch::Tensor audio_memory(const torch::Tensor& audio, int64_t frame_num, int64_t* frames);
  // Keeps the frozen parts frozen: autoencoder in eval mode, conv extractor without grads.
  void train(bool on = true) override;

  Wav2Vec2Model audio_encoder{nullptr};
  torch::nn::Linear audio_feature_map{nullptr}, vertice_map{nullptr}, feat_map{nullptr};
  torch::Tensor ppe;
  torch::nn::Dropout ppe_dropout{nullptr};
  torch::nn::Embedding learnable_style_emb{nullptr};
  VQAutoEncoder autoencoder{nullptr};

 private:
  struct Rollout {
    torch::Tensor feat;      // the last step's features (1, frames*H, C)
    torch::Tensor fed_back;  // (frames, V*3) the frame decoded at each step (no template)
  };
  // predict()'s autoregressive loop over `frames` steps on decoder memory and style (1, 1, F).
  Rollout autoregress(const torch::Tensor& memory, const torch::Tensor& style, int64_t frames,
                      const std::function<void(int64_t, int64_t)>& on_frame = {});
  torch::Tensor add_ppe(const torch::Tensor& x);
  CodeTalkerConfig c_;
  std::vector<DecoderLayer> layers_;
};
TORCH_MODULE(CodeTalker);

}  // namespace codetalker
