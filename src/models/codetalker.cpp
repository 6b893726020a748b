#include "codetalker/models/codetalker.h"

#include <torch/torch.h>

#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/nn/bf16.h"
#include "codetalker/nn/transformer.h"

namespace codetalker {

namespace tnn = torch::nn;

// ---------------------------------------------------------------- encodings and masks

torch::Tensor periodic_positional_table(int64_t d, int64_t period, int64_t max_len) {
  auto pe = nn::sinusoid_table(period, d).unsqueeze(0);  // (1, period, d)
  return pe.repeat({1, max_len / period + 1, 1});
}

torch::Tensor biased_causal_mask(int64_t n_head, int64_t T, int64_t period, int64_t row0) {
  // get_slopes_power_of_2: start = 2^(-2^-(log2(n)-3)), slopes start^(i+1). Other n: the
  // original's interleaving rule for non powers of two.
  std::function<std::vector<double>(int64_t)> slopes_for = [&](int64_t n) {
    auto pow2 = [](int64_t m) {
      const double start = std::pow(2.0, -std::pow(2.0, -(std::log2(static_cast<double>(m)) - 3)));
      std::vector<double> s;
      for (int64_t i = 0; i < m; ++i) s.push_back(start * std::pow(start, static_cast<double>(i)));
      return s;
    };
    const double l = std::log2(static_cast<double>(n));
    if (l == std::floor(l)) return pow2(n);
    const int64_t closest = int64_t(1) << static_cast<int64_t>(std::floor(l));
    auto s = pow2(closest);
    auto extra = slopes_for(2 * closest);
    for (size_t i = 0; i < extra.size() && static_cast<int64_t>(s.size()) < n; i += 2) s.push_back(extra[i]);
    return s;
  };
  std::vector<float> slopes;
  for (double s : slopes_for(n_head)) slopes.push_back(static_cast<float>(s));
  auto i = torch::arange(row0, T, torch::kLong).unsqueeze(1), j = torch::arange(T, torch::kLong).unsqueeze(0);
  auto diff = i - j;
  // -floor((i-j)/p) for j <= i, computed in integers then as float32 as the original table.
  auto alibi = torch::where(diff >= 0, -torch::div(diff, period, "floor"), torch::zeros_like(diff)).to(torch::kFloat);
  auto bias = torch::tensor(slopes).view({-1, 1, 1}) * alibi.unsqueeze(0);
  auto causal = torch::zeros({T - row0, T}).masked_fill(diff < 0, -std::numeric_limits<float>::infinity());
  return causal.unsqueeze(0) + bias;
}

torch::Tensor alignment_mask(Variant dataset, int64_t T, int64_t S, int64_t row0) {
  auto i = torch::arange(row0, T, torch::kLong).unsqueeze(1), s = torch::arange(S, torch::kLong).unsqueeze(0);
  if (dataset == Variant::BIWI) return (s < 2 * i) | (s >= 2 * i + 2);
  return s != i;
}

// ---------------------------------------------------------------- attention and decoder layer

MultiheadAttentionImpl::MultiheadAttentionImpl(int64_t dim, int64_t heads_, double dropout_)
    : heads(heads_), dropout(dropout_) {
  in_proj_weight = register_parameter("in_proj_weight", torch::empty({3 * dim, dim}));
  in_proj_bias = register_parameter("in_proj_bias", torch::zeros({3 * dim}));
  out_proj = register_module("out_proj", tnn::Linear(dim, dim));
  tnn::init::xavier_uniform_(in_proj_weight);
  torch::NoGradGuard g;
  out_proj->bias.zero_();
}

torch::Tensor MultiheadAttentionImpl::forward(const torch::Tensor& q_in, const torch::Tensor& kv,
                                              const torch::Tensor& mask) {
  return attend(q_in, project_kv(kv), mask);
}

AttentionKV MultiheadAttentionImpl::project_kv(const torch::Tensor& kv) {
  const int64_t B = kv.size(0), S = kv.size(1), E = kv.size(2), hd = E / heads;
  const int64_t E2 = in_proj_weight.size(1);
  auto w = in_proj_weight.slice(0, E2, 3 * E2).chunk(2, 0);
  auto b = in_proj_bias.slice(0, E2, 3 * E2).chunk(2, 0);
  return {torch::linear(kv, w[0], b[0]).view({B, S, heads, hd}).transpose(1, 2),
          torch::linear(kv, w[1], b[1]).view({B, S, heads, hd}).transpose(1, 2)};
}

torch::Tensor MultiheadAttentionImpl::attend(const torch::Tensor& q_in, const AttentionKV& kv,
                                             const torch::Tensor& mask) {
  const int64_t B = q_in.size(0), T = q_in.size(1), S = kv.k.size(2), E = q_in.size(2), hd = E / heads;
  auto q = torch::linear(q_in, in_proj_weight.slice(0, 0, E), in_proj_bias.slice(0, 0, E))
               .view({B, T, heads, hd})
               .transpose(1, 2);
  const auto& k = kv.k;
  const auto& v = kv.v;
  auto att = torch::matmul(q / std::sqrt(static_cast<double>(hd)), k.transpose(-2, -1));  // (B, h, T, S)
  if (mask.defined()) {
    torch::Tensor m = mask;
    if (m.scalar_type() == torch::kBool)
      m = torch::zeros(m.sizes(), att.options()).masked_fill(m, -std::numeric_limits<float>::infinity());
    // A 3-D mask is (B*heads, T, S): with B = 1 one slice per head, as the original uses it.
    att = att + (m.dim() == 3 ? m.view({-1, heads, T, S}) : m);
  }
  att = torch::dropout(torch::softmax(att, -1), dropout, is_training());
  auto out = torch::matmul(att, v).transpose(1, 2).reshape({B, T, E});
  return out_proj->forward(out);
}

DecoderLayerImpl::DecoderLayerImpl(int64_t dim, int64_t heads, int64_t ffn, double dropout_) : dropout(dropout_) {
  self_attn = register_module("self_attn", MultiheadAttention(dim, heads, dropout_));
  multihead_attn = register_module("multihead_attn", MultiheadAttention(dim, heads, dropout_));
  linear1 = register_module("linear1", tnn::Linear(dim, ffn));
  linear2 = register_module("linear2", tnn::Linear(ffn, dim));
  auto ln = [&] { return tnn::LayerNorm(tnn::LayerNormOptions({dim}).eps(1e-5)); };
  norm1 = register_module("norm1", ln());
  norm2 = register_module("norm2", ln());
  norm3 = register_module("norm3", ln());
}

torch::Tensor DecoderLayerImpl::forward(torch::Tensor x, const torch::Tensor& memory, const torch::Tensor& tgt_mask,
                                        const torch::Tensor& memory_mask, DecoderLayerCache* cache) {
  const bool tr = is_training();
  AttentionKV self_kv = self_attn->project_kv(x), mem_kv;
  if (cache) {
    // Keys/values in buffers that double when full: appending is amortised O(rows).
    const int64_t n = cache->rows, k = x.size(1);
    if (!cache->self.k.defined() || n + k > cache->self.k.size(2)) {
      auto grow = [&](const torch::Tensor& old, const torch::Tensor& like) {
        auto sz = like.sizes().vec();
        sz[2] = std::max<int64_t>(2 * (n + k), 16);
        auto t = torch::empty(sz, like.options());
        if (n) t.narrow(2, 0, n).copy_(old.narrow(2, 0, n));
        return t;
      };
      cache->self = {grow(cache->self.k, self_kv.k), grow(cache->self.v, self_kv.v)};
    }
    cache->self.k.narrow(2, n, k).copy_(self_kv.k);
    cache->self.v.narrow(2, n, k).copy_(self_kv.v);
    cache->rows = n + k;
    self_kv = {cache->self.k.narrow(2, 0, n + k), cache->self.v.narrow(2, 0, n + k)};
    if (!cache->memory.k.defined()) cache->memory = multihead_attn->project_kv(memory);
    mem_kv = cache->memory;
  } else {
    mem_kv = multihead_attn->project_kv(memory);
  }
  x = norm1->forward(x + torch::dropout(self_attn->attend(x, self_kv, tgt_mask), dropout, tr));
  x = norm2->forward(x + torch::dropout(multihead_attn->attend(x, mem_kv, memory_mask), dropout, tr));
  auto ff = linear2->forward(torch::dropout(torch::relu(linear1->forward(x)), dropout, tr));
  return norm3->forward(x + torch::dropout(ff, dropout, tr));
}

// ---------------------------------------------------------------- shared stage-II parts

void check_stage2_config(const CodeTalkerConfig& c) {
  if (c.n_head <= 0 || c.feature_dim % c.n_head) throw Error("stage II: feature_dim must be divisible by n_head");
  if (c.period <= 0) throw Error("stage II: period must be positive");
  if (c.vertice_dim != c.vq.in_dim)
    throw Error("stage II: vertice_dim (" + std::to_string(c.vertice_dim) + ") differs from the stage-I in_dim (" +
                std::to_string(c.vq.in_dim) + ")");
}

void register_cross_modal_parts(tnn::Module& owner, const CodeTalkerConfig& c, torch::Tensor* ppe,
                                tnn::Dropout* ppe_dropout, std::vector<DecoderLayer>* layers) {
  const int64_t F = c.feature_dim;
  auto ppe_mod = std::make_shared<tnn::Module>();
  *ppe = ppe_mod->register_buffer("pe", periodic_positional_table(F, c.period));
  *ppe_dropout = ppe_mod->register_module("dropout", tnn::Dropout(c.dropout));
  owner.register_module("PPE", ppe_mod);
  auto dec = std::make_shared<tnn::Module>();
  auto list = dec->register_module("layers", tnn::ModuleList());
  for (int64_t i = 0; i < c.num_layers; ++i) {
    layers->push_back(DecoderLayer(F, c.n_head, 2 * F, c.dropout));
    list->push_back(layers->back());
  }
  owner.register_module("transformer_decoder", dec);
}

void register_style_and_frozen_stage1(tnn::Module& owner, const CodeTalkerConfig& c, tnn::Embedding* style,
                                      VQAutoEncoder* autoencoder) {
  *style = owner.register_module("learnable_style_emb", tnn::Embedding(c.n_subjects, c.feature_dim));
  *autoencoder = owner.register_module("autoencoder", VQAutoEncoder(c.vq));
  for (auto& p : (*autoencoder)->parameters()) p.set_requires_grad(false);
}

torch::Tensor add_periodic_positions(const torch::Tensor& x, const torch::Tensor& ppe, int64_t period, int64_t row0) {
  // pe[k mod period]: equal to the released buffer's first rows, for any length.
  const int64_t T = x.size(1);
  torch::Tensor pe = row0 + T <= ppe.size(1)
                         ? ppe.slice(1, row0, row0 + T)
                         : ppe.index_select(1, torch::arange(row0, row0 + T, torch::kLong).remainder(period));
  return x + pe;
}

torch::Tensor run_cross_modal_decoder(const std::vector<DecoderLayer>& layers, const CodeTalkerConfig& c,
                                      const torch::Tensor& inputs, const torch::Tensor& memory) {
  const int64_t T = inputs.size(1);
  auto tgt_mask = biased_causal_mask(c.n_head, T, c.period);
  auto mem_mask = alignment_mask(c.dataset, T, memory.size(1));
  auto h = inputs;
  for (auto l : layers) h = l->forward(h, memory, tgt_mask, mem_mask);  // holders copied: forward() is not const
  return h;
}

torch::Tensor speech_memory(Wav2Vec2Model& encoder, tnn::Linear& map, Variant dataset, const torch::Tensor& audio,
                            int64_t frame_num, int64_t* frames) {
  const AudioMode mode = dataset == Variant::BIWI ? AudioMode::BIWI : AudioMode::Vocaset;
  auto hidden = encoder->forward(audio, mode, frame_num).last_hidden_state;
  if (frames) *frames = dataset == Variant::BIWI ? hidden.size(1) / 2 : hidden.size(1);
  return nn::linear(map, hidden);
}

int64_t stage2_frames_for_samples(const CodeTalkerConfig& c, int64_t samples) {
  const int64_t t50 = c.wav2vec2.conv_frames(samples);
  return c.dataset == Variant::BIWI ? t50 / 2 : frames_30fps(t50);
}

int64_t align_motion_to_memory(Variant dataset, const torch::Tensor& memory, torch::Tensor* vertices) {
  int64_t frame_num = vertices->size(1);
  if (dataset == Variant::BIWI && memory.size(1) < frame_num * 2) {
    // Audio shorter than the motion: the motion is cut to the audio, as the original.
    frame_num = memory.size(1) / 2;
    *vertices = vertices->slice(1, 0, frame_num);
  }
  if (frame_num == 0) throw Error("stage II: no frame left after aligning audio and motion");
  return frame_num;
}

torch::Tensor checked_template(const CodeTalkerConfig& c, const torch::Tensor& tmpl) {
  auto t = tmpl.reshape({1, 1, -1});
  if (t.size(2) != c.vertice_dim)
    throw Error("template has " + std::to_string(t.size(2) / 3) + " vertices, the model expects " +
                std::to_string(c.vertice_dim / 3));
  return t;
}

torch::Tensor style_from_table(const tnn::Embedding& table, const Style& s) {
  const int64_t n = table->weight.size(0);
  auto check = [&](int64_t i) {
    if (i < 0 || i >= n)
      throw Error("condition index " + std::to_string(i) + " out of range (" + std::to_string(n) +
                  " training subjects)");
  };
  check(s.condition);
  auto e = table->weight[s.condition].view({1, 1, -1});
  if (s.condition2) {
    check(*s.condition2);
    auto e2 = table->weight[*s.condition2].view({1, 1, -1});
    e = e * s.weight + e2 * (1 - s.weight);
  }
  return e;
}

// ---------------------------------------------------------------- CodeTalker

CodeTalkerImpl::CodeTalkerImpl(const CodeTalkerConfig& c) : c_(c) {
  const int64_t F = c.feature_dim;
  check_stage2_config(c);
  audio_encoder = register_module("audio_encoder", Wav2Vec2Model(c.wav2vec2));
  audio_encoder->freeze_feature_extractor();
  audio_feature_map = register_module("audio_feature_map", tnn::Linear(c.wav2vec2.hidden_size, F));
  vertice_map = register_module("vertice_map", tnn::Linear(c.vertice_dim, F));
  register_cross_modal_parts(*this, c, &ppe, &ppe_dropout, &layers_);
  feat_map = register_module("feat_map", tnn::Linear(tnn::LinearOptions(F, c.vq.face_quan_num * c.vq.zquant_dim).bias(false)));
  {
    torch::NoGradGuard g;
    feat_map->weight.zero_();  // the released code zero-initialises it
  }
  register_style_and_frozen_stage1(*this, c, &learnable_style_emb, &autoencoder);
}

void CodeTalkerImpl::train(bool on) {
  torch::nn::Module::train(on);
  autoencoder->eval();
}

torch::Tensor CodeTalkerImpl::add_ppe(const torch::Tensor& x) {
  return ppe_dropout->forward(add_periodic_positions(x, ppe, c_.period));
}

torch::Tensor CodeTalkerImpl::style_embedding(const Style& s) { return style_from_table(learnable_style_emb, s); }

torch::Tensor CodeTalkerImpl::decode_step(const torch::Tensor& inputs, const torch::Tensor& memory) {
  return feat_map->forward(run_cross_modal_decoder(layers_, c_, inputs, memory));
}

int64_t CodeTalkerImpl::frames_for_samples(int64_t samples) const { return stage2_frames_for_samples(c_, samples); }

torch::Tensor CodeTalkerImpl::audio_memory(const torch::Tensor& audio, int64_t frame_num, int64_t* frames) {
  return speech_memory(audio_encoder, audio_feature_map, c_.dataset, audio, frame_num, frames);
}

torch::Tensor CodeTalkerImpl::loss(const torch::Tensor& audio, const torch::Tensor& tmpl, torch::Tensor vertices,
                                   int64_t condition, double motion_weight, double reg_weight,
                                   StageIILosses* report, double own_frames) {
  const int64_t H = c_.vq.face_quan_num;
  auto t = tmpl.unsqueeze(1);
  auto memory = audio_memory(audio, vertices.size(1), nullptr);
  const int64_t frame_num = align_motion_to_memory(c_.dataset, memory, &vertices);
  // Targets: the frozen encoder's quantized (straight-through) codes, (1, T*H, C).
  auto feat_q_gt = autoencoder->encode(vertices - t).z_q.permute({0, 2, 1}).detach();
  auto style = style_embedding({condition, std::nullopt, 1.0});
  // Teacher forcing: [template, M[:-1]] - template; the first input is vertice_map(0) incl. bias.
  auto previous = vertices.slice(1, 0, frame_num - 1) - t;
  if (own_frames > 0 && frame_num > 1) {
    // Scheduled sampling: each previous frame is, with probability own_frames, the one the
    // model itself fed back when run as predict() does (eval mode, no gradient), so that it
    // learns to follow the speech from its own frames rather than copy the true ones.
    torch::Tensor own;
    {
      torch::NoGradGuard ng;
      const bool was_training = is_training();
      eval();
      own = autoregress(memory.detach(), style.detach(), frame_num - 1).fed_back.unsqueeze(0);
      train(was_training);
    }
    auto pick = torch::rand({1, frame_num - 1, 1}) < own_frames;
    previous = torch::where(pick, own, previous);
  }
  auto inputs = torch::cat({torch::zeros_like(t), previous}, 1);
  inputs = add_ppe(vertice_map->forward(inputs) + style);
  auto feat = decode_step(inputs, memory);
  feat = feat.reshape({feat.size(0), feat.size(1) * H, -1});
  auto q = autoencoder->quantize->forward(feat);
  auto out = autoencoder->decode(q.z_q) + t;
  auto loss_motion = torch::mse_loss(out, vertices);
  auto loss_reg = torch::mse_loss(feat, feat_q_gt);
  auto loss = motion_weight * loss_motion + reg_weight * loss_reg;
  if (report) {
    report->loss = loss.item<double>();
    report->loss_motion = loss_motion.item<double>();
    report->loss_reg = loss_reg.item<double>();
    report->frames_used = frame_num;
  }
  return loss;
}

CodeTalkerImpl::Rollout CodeTalkerImpl::autoregress(const torch::Tensor& memory, const torch::Tensor& style,
                                                   int64_t frames, const std::function<void(int64_t, int64_t)>& on_frame) {
  const int64_t H = c_.vq.face_quan_num;
  std::vector<torch::Tensor> fed_back;
  auto seq = style;  // the first input has no vertice_map bias
  Rollout r;
  for (int64_t i = 0; i < frames; ++i) {
    r.feat = decode_step(add_ppe(seq), memory);
    r.feat = r.feat.reshape({1, r.feat.size(1) * H, -1});
    auto q = autoencoder->quantize->forward(r.feat).z_q;
    torch::Tensor v;
    if (i == 0)
      v = autoencoder->decode(torch::cat({q, q}, -1)).select(1, 0);  // a 1-frame decode needs 2 frames of codes
    else
      v = autoencoder->decode(q).select(1, -1);  // re-decodes the whole prefix, as released
    fed_back.push_back(v);
    if (i != frames - 1) seq = torch::cat({seq, (vertice_map->forward(v) + style.squeeze(1)).unsqueeze(1)}, 1);
    if (on_frame) on_frame(i + 1, frames);
  }
  r.fed_back = torch::cat(fed_back, 0);
  return r;
}

torch::Tensor CodeTalkerImpl::predict(const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& s,
                                      PredictTrace* trace, const std::function<void(int64_t, int64_t)>& on_frame) {
  auto t = checked_template(c_, tmpl);
  auto style = style_embedding(s);
  int64_t frames = 0;
  auto memory = audio_memory(audio, 0, &frames);
  if (frames <= 0) throw Error("audio too short for one animation frame");
  if (trace) trace->audio_features = memory;
  Rollout r = autoregress(memory, style, frames, on_frame);
  auto q = autoencoder->quantize->forward(r.feat);
  if (trace) {
    trace->feat_out = r.feat;
    trace->indices = q.indices;
    trace->step_frames = r.fed_back;
  }
  return (autoencoder->decode(q.z_q) + t).squeeze(0);
}

}  // namespace codetalker
