#include "codetalker/models/codetalker_ce.h"

#include <torch/torch.h>

#include <algorithm>
#include <random>

#include "codetalker/io/error.h"

namespace codetalker {

namespace tnn = torch::nn;

void SamplingOptions::validate() const {
  if (!(temperature >= 0)) throw Error("sampling: temperature must be >= 0 (0 = greedy), got " + std::to_string(temperature));
  if (!(top_p > 0 && top_p <= 1)) throw Error("sampling: top-p must be in (0, 1], got " + std::to_string(top_p));
}

CodeTalkerCEImpl::CodeTalkerCEImpl(const CodeTalkerConfig& c) : c_(c) {
  check_stage2_config(c);
  if (c.vq.quant_factor != 0)
    throw Error("decoder ce: the stage-I quant_factor must be 0 (one code frame per motion frame), got " +
                std::to_string(c.vq.quant_factor));
  const int64_t F = c.feature_dim, H = c.vq.face_quan_num, N = c.vq.n_embed, C = c.vq.zquant_dim;
  audio_encoder = register_module("audio_encoder", Wav2Vec2Model(c.wav2vec2));
  audio_encoder->freeze_feature_extractor();
  audio_feature_map = register_module("audio_feature_map", tnn::Linear(c.wav2vec2.hidden_size, F));
  code_embedding = register_module("code_embedding", tnn::Embedding(N + 1, C));  // row N: the start token
  code_map = register_module("code_map", tnn::Linear(H * C, F));
  register_cross_modal_parts(*this, c, &ppe, &ppe_dropout, &layers_);
  logit_map = register_module("logit_map", tnn::Linear(F, H * N));
  {
    torch::NoGradGuard g;  // uniform distributions at the start (CE = log N), like feat_map's zero start
    logit_map->weight.zero_();
    logit_map->bias.zero_();
  }
  register_style_and_frozen_stage1(*this, c, &learnable_style_emb, &autoencoder);
}

void CodeTalkerCEImpl::train(bool on) {
  torch::nn::Module::train(on);
  autoencoder->eval();
}

torch::Tensor CodeTalkerCEImpl::audio_memory(const torch::Tensor& audio, int64_t frame_num, int64_t* frames) {
  return speech_memory(audio_encoder, audio_feature_map, c_.dataset, audio, frame_num, frames);
}

torch::Tensor CodeTalkerCEImpl::inputs_for(const torch::Tensor& prev_codes, const torch::Tensor& style) {
  const int64_t T = prev_codes.size(0);
  auto e = code_embedding->forward(prev_codes).reshape({1, T, -1});  // (1, T, H*C)
  return code_map->forward(e) + style;
}

torch::Tensor CodeTalkerCEImpl::logits(const torch::Tensor& memory, const torch::Tensor& codes,
                                       const torch::Tensor& style) {
  const int64_t T = codes.size(0), H = c_.vq.face_quan_num;
  if (codes.dim() != 2 || codes.size(1) != H)
    throw Error("decoder ce: codes must be (T, " + std::to_string(H) + "), got " + c10::str(codes.sizes()));
  // Teacher forcing: frame i reads frame i−1's codes, frame 0 the start token.
  auto start = torch::full({1, H}, start_token(), codes.options().dtype(torch::kLong));
  auto prev = torch::cat({start, codes.slice(0, 0, T - 1)}, 0);
  auto x = ppe_dropout->forward(add_periodic_positions(inputs_for(prev, style), ppe, c_.period));
  auto h = run_cross_modal_decoder(layers_, c_, x, memory);
  return logit_map->forward(h).view({T, H, c_.vq.n_embed});
}

namespace {

// One code per head from logits (H, N): argmax, or a sample from the tempered top-p nucleus.
torch::Tensor choose_codes(const torch::Tensor& logits, const SamplingOptions& s, std::mt19937_64& rng) {
  if (s.temperature == 0) return logits.argmax(-1);
  auto p = torch::softmax(logits.to(torch::kDouble) / s.temperature, -1).cpu();
  auto sorted = p.sort(-1, /*descending=*/true);
  auto probs = std::get<0>(sorted).contiguous(), order = std::get<1>(sorted).contiguous();
  const int64_t H = p.size(0), N = p.size(1);
  auto out = torch::empty({H}, torch::kLong);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (int64_t h = 0; h < H; ++h) {
    const double* ph = probs.data_ptr<double>() + h * N;
    // The nucleus: the fewest most likely codes whose mass reaches top_p (at least one).
    int64_t k = 0;
    double mass = 0;
    while (k < N && (k == 0 || mass < s.top_p)) mass += ph[k++];
    double u = uni(rng) * mass, acc = 0;
    int64_t pick = k - 1;
    for (int64_t j = 0; j < k; ++j) {
      acc += ph[j];
      if (u < acc) {
        pick = j;
        break;
      }
    }
    out[h] = order[h][pick].item<int64_t>();
  }
  return out.to(logits.device());
}

}  // namespace

torch::Tensor CodeTalkerCEImpl::generate(const torch::Tensor& memory, const torch::Tensor& style, int64_t frames,
                                         const SamplingOptions& s, torch::Tensor* step_logits,
                                         const std::function<void(int64_t, int64_t)>& on_frame) {
  s.validate();
  const int64_t H = c_.vq.face_quan_num, S = memory.size(1);
  std::mt19937_64 rng(s.seed);
  // Incremental decoding: each layer caches its self-attention keys/values and the memory's,
  // so step i projects one row and attends over i+1 rows (no re-run of the prefix).
  std::vector<DecoderLayerCache> cache(layers_.size());
  auto prev = torch::full({1, H}, start_token(), torch::TensorOptions().dtype(torch::kLong).device(memory.device()));
  std::vector<torch::Tensor> codes, all_logits;
  for (int64_t i = 0; i < frames; ++i) {
    auto x = ppe_dropout->forward(add_periodic_positions(inputs_for(prev, style), ppe, c_.period, i));
    auto tgt = biased_causal_mask(c_.n_head, i + 1, c_.period, i).to(x.device());  // (heads, 1, i+1)
    auto mem = alignment_mask(c_.dataset, i + 1, S, i).to(x.device());            // (1, S)
    for (size_t l = 0; l < layers_.size(); ++l) x = layers_[l]->forward(x, memory, tgt, mem, &cache[l]);
    auto lg = logit_map->forward(x).view({H, c_.vq.n_embed});
    auto code = choose_codes(lg, s, rng);
    codes.push_back(code);
    if (step_logits) all_logits.push_back(lg);
    prev = code.view({1, H});
    if (on_frame) on_frame(i + 1, frames);
  }
  if (step_logits) *step_logits = torch::stack(all_logits, 0);
  return torch::stack(codes, 0);
}

torch::Tensor CodeTalkerCEImpl::predict(const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& st,
                                        const SamplingOptions& s, CETrace* trace,
                                        const std::function<void(int64_t, int64_t)>& on_frame) {
  s.validate();
  auto t = checked_template(c_, tmpl);
  auto style = style_embedding(st);
  int64_t frames = 0;
  auto memory = audio_memory(audio, 0, &frames);
  if (frames <= 0) throw Error("audio too short for one animation frame");
  torch::Tensor lg;
  auto idx = generate(memory, style, frames, s, trace ? &lg : nullptr, on_frame);
  if (trace) {
    trace->audio_features = memory;
    trace->logits = lg;
    trace->indices = idx;
  }
  auto codes = autoencoder->codes_from_indices(idx.unsqueeze(0));  // (1, C, T*H)
  return (autoencoder->decode(codes) + t).squeeze(0);
}

torch::Tensor CodeTalkerCEImpl::target_codes(const torch::Tensor& offsets) {
  torch::NoGradGuard ng;
  return autoencoder->encode(offsets).indices.view({-1, c_.vq.face_quan_num});
}

torch::Tensor CodeTalkerCEImpl::soft_codes(const torch::Tensor& logits) {
  const int64_t T = logits.size(0), H = logits.size(1);
  auto feat = torch::matmul(torch::softmax(logits, -1), autoencoder->quantize->embedding->weight);  // (T, H, C)
  return feat.reshape({1, T * H, -1}).permute({0, 2, 1});
}

torch::Tensor CodeTalkerCEImpl::loss(const torch::Tensor& audio, const torch::Tensor& tmpl, torch::Tensor vertices,
                                     int64_t condition, const CEWeights& w, CELosses* report) {
  const int64_t N = c_.vq.n_embed;
  auto t = tmpl.unsqueeze(1);
  auto memory = audio_memory(audio, vertices.size(1), nullptr);
  const int64_t frame_num = align_motion_to_memory(c_.dataset, memory, &vertices);
  torch::Tensor targets, zq;
  {
    torch::NoGradGuard ng;  // the frozen encoder's codes: indices for CE, z_q for L_reg
    auto q = autoencoder->encode(vertices - t);
    targets = q.indices.view({frame_num, -1});
    zq = q.z_q;  // (1, C, T*H)
  }
  auto lg = logits(memory, targets, style_embedding({condition, std::nullopt, 1.0}));
  auto ce = torch::nn::functional::cross_entropy(lg.reshape({-1, N}), targets.reshape({-1}));
  torch::Tensor loss, reg, motion;
  auto add = [&](double weight, const torch::Tensor& term) {  // a zero weight adds no gradient path
    if (weight != 0) loss = loss.defined() ? loss + weight * term : weight * term;
  };
  auto soft_terms = [&] {
    auto soft = soft_codes(lg);
    reg = torch::mse_loss(soft, zq);
    motion = torch::mse_loss(autoencoder->decode(soft) + t, vertices);
  };
  if (w.reg != 0 || w.motion != 0) {
    soft_terms();
  } else {
    torch::NoGradGuard ng;  // reported only
    soft_terms();
  }
  add(w.ce, ce);
  add(w.reg, reg);
  add(w.motion, motion);
  if (!loss.defined()) throw Error("decoder ce: ce_weight, reg_weight and motion_weight are all 0");
  if (report) {
    torch::NoGradGuard ng;
    report->loss = loss.item<double>();
    report->ce = ce.item<double>();
    report->accuracy = (lg.argmax(-1) == targets).to(torch::kDouble).mean().item<double>();
    report->loss_reg = reg.item<double>();
    report->loss_motion = motion.item<double>();
    report->frames_used = frame_num;
  }
  return loss;
}

}  // namespace codetalker
