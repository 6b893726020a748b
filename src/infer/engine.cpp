// The inference engine (algorithms in engine.h). What lives here rather than in the
// modules' forward() is only what is genuinely different from running the layers over a
// whole sequence: per-layer key/value caches (all rows for exact, a window for cached), the
// cross-attention folded onto blocks of audio memory, the stage-I conv kept as stacked taps
// so only the last rows are recomputed, InstanceNorm as running sums, single-row products
// through BLAS gemv or the half-precision kernel, and the folded feedback matrix. The plain
// layer maths it needs are the functional ops the modules use too (torch::layer_norm, the
// same weights read in place): no second copy of a layer's definition.
#include "codetalker/infer/engine.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <tuple>
#include <vector>

#include "codetalker/infer/fold_cache.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "gemv.h"

namespace codetalker::infer {

using torch::Tensor;

bool engine_supports(const CodeTalkerConfig& c) { return c.vq.quant_factor == 0; }

AudioUnits::AudioUnits(const CodeTalkerConfig& c) {
  const auto& t = dataset_traits(c);
  samples = t.unit_samples;
  frames = t.unit_frames;
  rows_per_frame = t.audio_rows_per_frame;
  const int64_t hop = 16000 / 50;  // samples per wav2vec2 row (50 per second)
  tail = std::max<int64_t>(0, c.wav2vec2.receptive_field() - hop);
}

AudioUnits::Call AudioUnits::call(int64_t u0, int64_t u1, int64_t ctx, int64_t la, bool last, int64_t received,
                                  int64_t total_frames) const {
  ctx = std::min(ctx, u0);
  Call k;
  k.a0 = (u0 - ctx) * samples;
  int64_t keep;
  if (!last) {
    k.a1 = (u1 + la) * samples + tail;
    k.frame_num = (ctx + (u1 - u0) + la) * frames;
    keep = (u1 - u0) * frames;
  } else {
    k.a1 = received;
    keep = total_frames - u0 * frames;
    k.frame_num = total_frames - (u0 - ctx) * frames;
  }
  k.r0 = ctx * frames * rows_per_frame;
  k.r1 = k.r0 + std::max<int64_t>(0, keep) * rows_per_frame;
  return k;
}

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

// ---------------------------------------------------------------- final decode

torch::Tensor decode_codes(CodeTalker& model, const torch::Tensor& codes, const EngineOptions& opts) {
  torch::NoGradGuard ng;
  auto& ae = model->autoencoder;
  const auto& vq = ae->config();
  const int64_t HC = vq.face_quan_num * vq.zquant_dim;
  const int64_t T = codes.size(2) / vq.face_quan_num;
  const int64_t L = 2 * std::max<int64_t>(opts.window, 1);
  if ((opts.mode != Mode::Window && opts.mode != Mode::Cached) || T <= L || !engine_supports(model->config()))
    return ae->decode(codes).squeeze(0);
  auto& dec = ae->decoder;
  // Holders copied: the accessors are const, forward() is not.
  auto pre = dec->embedding_pre();
  auto block = dec->expander_blocks().at(0);
  auto emb = dec->embedding();
  auto pos = dec->pos_embedding();
  auto transformer = dec->transformer();
  auto output = dec->output();
  // Per-frame code vectors → expander conv + LeakyReLU + InstanceNorm over the whole clip
  // (linear in T), then the transformer and output projection per window.
  auto z = codes.permute({0, 2, 1}).reshape({1, T, HC});
  if (pre) z = pre->forward(z);
  auto h = block->forward(z.permute({0, 2, 1}).contiguous());  // (1, D, T)
  h = emb->forward(h.permute({0, 2, 1}));                       // (1, T, D)
  h = pos->forward(h);
  // The output projection is linear: cross-fading the transformer outputs and projecting once
  // equals cross-fading the projected windows.
  const int64_t hop = L / 2;
  auto out = torch::zeros({T, h.size(2)}, codes.options());
  auto wsum = torch::zeros({T, 1}, codes.options());
  for (int64_t s = 0;; s += hop) {
    const int64_t e = std::min(T, s + L), s0 = e - s < L ? std::max<int64_t>(0, e - L) : s;
    auto y = transformer->forward(h.slice(1, s0, e)).squeeze(0);  // (e−s0, D)
    auto t = torch::arange(s0, e, codes.options()).unsqueeze(1);
    auto w = torch::minimum(t - s0 + 1, static_cast<double>(e) - t);  // tent
    out.slice(0, s0, e).add_(y * w);
    wsum.slice(0, s0, e).add_(w);
    if (e == T) break;
  }
  return nn::linear(output, out / wsum);
}

// ---------------------------------------------------------------- predict

namespace {

// Window and cached modes: clips longer than 2·kBlockS + kContextS are encoded in blocks of
// kBlockS seconds with kContextS of audio on either side, so the speech encoder's time and
// memory grow linearly with the clip (its attention is otherwise quadratic in it).
constexpr double kBlockS = 10.0, kContextS = 2.0;

Tensor blocked_audio_memory(CodeTalker& model, const Tensor& audio, int64_t* frames) {
  const int64_t samples = audio.size(-1);
  if (samples < static_cast<int64_t>((2 * kBlockS + kContextS) * 16000)) return model->audio_memory(audio, 0, frames);
  const AudioUnits units(model->config());
  const int64_t total = model->frames_for_samples(samples);
  const double unit_s = static_cast<double>(units.samples) / 16000.0;
  const int64_t block = std::lround(kBlockS / unit_s), ctx = std::lround(kContextS / unit_s);
  auto flat = audio.reshape({1, samples});
  std::vector<Tensor> parts;
  for (int64_t u0 = 0;; u0 += block) {
    const bool last = (u0 + block + ctx) * units.samples + units.tail >= samples;
    const auto k = units.call(u0, u0 + block, ctx, ctx, last, samples, total);
    auto mem = model->audio_memory(flat.slice(1, k.a0, k.a1), k.frame_num, nullptr);
    parts.push_back(mem.slice(1, k.r0, std::min(mem.size(1), k.r1)));
    if (last) break;
  }
  if (frames) *frames = total;
  return torch::cat(parts, 1);
}

}  // namespace

torch::Tensor predict(CodeTalker& model, const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& style,
                      const EngineOptions& opts, PredictTrace* trace,
                      const std::function<void(int64_t, int64_t)>& on_frame, EngineStats* stats) {
  torch::NoGradGuard ng;
  EngineStats st;
  const double t0 = now_s();
  if (opts.mode == Mode::Reference || !engine_supports(model->config())) {
    // The released algorithm; its encoder time is measured separately for the benchmark table.
    auto out = model->predict(audio, tmpl, style, trace, on_frame);
    st.loop_s = now_s() - t0;
    st.frames = out.size(0);
    if (stats) *stats = st;
    return out;
  }
  const auto& c = model->config();
  auto t = tmpl.reshape({1, -1});
  if (t.size(1) != c.vertice_dim)
    throw Error("template has " + std::to_string(t.size(1) / 3) + " vertices, the model expects " +
                std::to_string(c.vertice_dim / 3));
  EngineOptions eo = opts;
  if (!eo.weights) eo.weights = EngineWeights::prepare(model, eo.mode == Mode::Cached, eo);
  const nn::Bf16Scope bf16(uses_bf16_products(eo) ? eo.weights->bf16() : nullptr);
  int64_t frames = 0;
  auto memory = eo.mode == Mode::Exact ? model->audio_memory(audio, 0, &frames) : blocked_audio_memory(model, audio, &frames);
  if (frames <= 0) throw Error("audio too short for one animation frame");
  if (trace) trace->audio_features = memory;
  const double t1 = now_s();
  st.wav2vec2_s = t1 - t0;
  DecoderState ds(model, style, eo);
  ds.add_memory(memory);
  std::vector<Tensor> fed;
  for (int64_t i = 0; i < frames; ++i) {
    auto v = ds.step(trace != nullptr);
    if (trace) fed.push_back(v.unsqueeze(0));
    if (on_frame) on_frame(i + 1, frames);
  }
  const double t2 = now_s();
  st.loop_s = t2 - t1;
  st.loop_flops = ds.flops();
  auto codes = ds.codes();
  // Where the final decode is one pass over the whole clip (exact mode; a window holding the
  // clip), it runs from the state: the clip's activations are there, and the packed weights the
  // loop used (the originals' pages stay given back).
  const bool whole = eo.mode == Mode::Exact || (eo.mode == Mode::Window && frames <= 2 * std::max<int64_t>(eo.window, 1));
  auto out = (whole ? ds.decode_all() : decode_codes(model, codes, eo)) + t;
  st.decode_s = now_s() - t2;
  st.frames = frames;
  if (trace) {
    trace->feat_out = ds.feat();
    trace->indices = ds.indices();
    trace->step_frames = torch::cat(fed, 0);
  }
  if (stats) *stats = st;
  return out;
}

}  // namespace codetalker::infer
