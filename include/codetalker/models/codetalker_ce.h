// The cross-entropy alternative cross-modal decoder of the CodeTalker supplement
// (Table 3; docs/CE_DECODER.md): instead of regressing stage-I code
// features from the past motion, it reads the past motion *codes* (the H code
// indices of the previous frame, embedded) and classifies, per frame and per
// factor head, the next code among the N codebook entries. Same speech encoder,
// style embedding, PPE, biased causal self-attention, alignment mask and decoder
// layers as CodeTalker (codetalker.h); the frozen stage-I model decodes the codes.
//
// State-dict names: audio_encoder.*, audio_feature_map.*, code_embedding.weight
// (N+1, C: N codes + the start token), code_map.* (H·C → F), PPE.pe,
// transformer_decoder.layers.N.*, logit_map.* (F → H·N), learnable_style_emb.weight,
// autoencoder.* (frozen, omitted from saved checkpoints as for CodeTalker).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>

#include <cstdint>
#include <functional>
#include <vector>

#include "codetalker/models/codetalker.h"

namespace codetalker {

// Loss = ce·CE + reg·MSE(soft, sg(z_q)) + motion·MSE(decode(soft) + template, M); soft = the
// softmax-weighted codebook entries. Table 3: {1,0,0}, {1,1,0}, {1,1,1}.
struct CEWeights {
  double ce = 1.0, reg = 0.0, motion = 0.0;
};

struct CELosses {
  double loss = 0, ce = 0, accuracy = 0, loss_reg = 0, loss_motion = 0;
  int64_t frames_used = 0;
};

// Inference: temperature 0 = greedy (argmax); > 0 samples each (frame, head) from
// softmax(logits / temperature) restricted to the top-p nucleus, with a generator seeded by `seed`.
struct SamplingOptions {
  double temperature = 0.0;
  double top_p = 1.0;
  uint64_t seed = 0;
  void validate() const;  // Error for temperature < 0 or top_p outside (0, 1]
};

struct CETrace {
  torch::Tensor audio_features;  // audio_feature_map output (1, S, F)
  torch::Tensor logits;          // (T, H, N) of each step
  torch::Tensor indices;         // (T, H) int64, the chosen codes
};

class CodeTalkerCEImpl : public torch::nn::Module {
 public:
  explicit CodeTalkerCEImpl(const CodeTalkerConfig& c);

  // Teacher-forced loss (training): audio (1, L) normalised, template (1, V*3), vertices (1, T, V*3).
  torch::Tensor loss(const torch::Tensor& audio, const torch::Tensor& tmpl, torch::Tensor vertices, int64_t condition,
                     const CEWeights& w, CELosses* report);

  // Teacher-forced logits (T, H, N): memory (1, S, F), codes (T, H) int64 of frames 0..T−1
  // (frame i's input is frame i−1's codes; frame 0's is the start token), style (1, 1, F).
  torch::Tensor logits(const torch::Tensor& memory, const torch::Tensor& codes, const torch::Tensor& style);

  // Autoregressive decoding of `frames` frames (KV-cached): the chosen codes (T, H); *step_logits (T, H, N).
  torch::Tensor generate(const torch::Tensor& memory, const torch::Tensor& style, int64_t frames,
                         const SamplingOptions& s, torch::Tensor* step_logits = nullptr,
                         const std::function<void(int64_t, int64_t)>& on_frame = {});

  // Speech → (T, V*3) with the template added: generate(), then the frozen codebook and decoder
  // once over all frames (the stage-I decoder is not causal).
  torch::Tensor predict(const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& style,
                        const SamplingOptions& s = {}, CETrace* trace = nullptr,
                        const std::function<void(int64_t, int64_t)>& on_frame = {});

  // Targets: the frozen stage-I encoder's code indices (T, H) of offsets (1, T, V*3).
  torch::Tensor target_codes(const torch::Tensor& offsets);
  // Softmax-weighted codebook entries (1, C, T*H) for logits (T, H, N), as the quantizer's z_q layout.
  torch::Tensor soft_codes(const torch::Tensor& logits);

  int64_t frames_for_samples(int64_t samples) const { return stage2_frames_for_samples(c_, samples); }
  torch::Tensor style_embedding(const Style& s) { return style_from_table(learnable_style_emb, s); }
  torch::Tensor audio_memory(const torch::Tensor& audio, int64_t frame_num, int64_t* frames);
  const CodeTalkerConfig& config() const { return c_; }
  int64_t start_token() const { return c_.vq.n_embed; }
  // Keeps the frozen parts frozen: autoencoder in eval mode.
  void train(bool on = true) override;

  Wav2Vec2Model audio_encoder{nullptr};
  torch::nn::Linear audio_feature_map{nullptr}, code_map{nullptr}, logit_map{nullptr};
  torch::nn::Embedding code_embedding{nullptr};
  torch::Tensor ppe;
  torch::nn::Dropout ppe_dropout{nullptr};
  torch::nn::Embedding learnable_style_emb{nullptr};
  VQAutoEncoder autoencoder{nullptr};

 private:
  // Decoder inputs (1, T, F) for codes (T, H) of the frames before: code_map(embeddings) + style.
  torch::Tensor inputs_for(const torch::Tensor& prev_codes, const torch::Tensor& style);
  CodeTalkerConfig c_;
  std::vector<DecoderLayer> layers_;
};
TORCH_MODULE(CodeTalkerCE);

}  // namespace codetalker
