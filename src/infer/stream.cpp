#include "codetalker/infer/stream.h"

#include <torch/torch.h>

#include <cmath>

#include "codetalker/infer/engine.h"
#include "codetalker/io/error.h"
#include "codetalker/models/wav2vec2_stream.h"
#include "codetalker/nn/bf16.h"

namespace codetalker::infer {

StreamEncoder parse_stream_encoder(const std::string& name) {
  if (name == "incremental") return StreamEncoder::Incremental;
  if (name == "window") return StreamEncoder::Window;
  throw Error("unknown stream encoder '" + name + "' (incremental or window)");
}

const char* stream_encoder_name(StreamEncoder e) { return e == StreamEncoder::Window ? "window" : "incremental"; }

struct Streamer::Impl {
  CodeTalker model{nullptr};
  StreamOptions o;
  AudioUnits units;  // block granularity: VOCASET 3 frames / 0.1 s, BIWI 1 / 0.04 s
  int64_t chunk_u = 1, la_u = 2, ctx_u = 10;
  torch::Tensor tmpl;
  std::unique_ptr<DecoderState> state;
  std::unique_ptr<Wav2Vec2Stream> enc;  // the incremental encoder (null: the window encoder)
  const nn::Bf16Weights* bf16_weights = nullptr;  // the encoder's bfloat16 products (cached mode)
  std::vector<float> audio;  // samples from `base` on
  int64_t base = 0, received = 0;
  int64_t fed = 0;  // samples given to the incremental encoder
  // Mean/variance of samples [0, stat_end), summed in sample order: each call normalises with
  // the statistics of the audio up to the end of what it encodes, so the frames do not depend
  // on how the audio was cut into push() calls.
  double sum = 0, sumsq = 0;
  int64_t stat_end = 0;
  int64_t encoded_u = 0;  // units whose memory rows are in the decoder
  int64_t emitted = 0;
  bool finished = false;

  // Normalised copy of samples [a0, a1) with the statistics of samples [0, a1).
  torch::Tensor chunk(int64_t a0, int64_t a1) {
    for (; stat_end < a1; ++stat_end) {
      const double x = audio[stat_end - base];
      sum += x;
      sumsq += x * x;
    }
    const double n = static_cast<double>(a1);
    const double mean = sum / n, var = std::max(0.0, sumsq / n - mean * mean);
    const double inv = 1.0 / std::sqrt(var + 1e-5);
    auto t = torch::empty({1, a1 - a0});
    float* p = t.data_ptr<float>();
    for (int64_t i = a0; i < a1; ++i) p[i - a0] = static_cast<float>((audio[i - base] - mean) * inv);
    return t;
  }

  // Encodes units [u0, u1) (final: up to the end of the audio) and runs the decoder.
  std::vector<float> encode(int64_t u0, int64_t u1, bool last) {
    torch::NoGradGuard ng;
    const nn::Bf16Scope bf16(bf16_weights);
    const int64_t total = last ? model->frames_for_samples(received) : 0;
    torch::Tensor mem;  // the block's decoder-memory rows
    if (enc) {
      // Samples up to the end of the block's look-ahead (the same positions however the audio
      // was pushed), then the rows not yet committed; the block's become memory.
      const int64_t a1 = last ? received : (u1 + la_u) * units.samples + units.tail;
      enc->feed(audio.data() + (fed - base), a1 - fed);
      fed = a1;
      auto hidden =
          last ? enc->finish(total * units.rows_per_frame) : enc->encode((u1 - u0) * units.frames * units.rows_per_frame);
      if (hidden.size(0) > 0) mem = nn::linear(model->audio_feature_map, hidden);
      drop_audio_before(fed);
    } else {
      const auto k = units.call(u0, u1, ctx_u, la_u, last, received, total);
      if (k.r1 > k.r0) {
        auto all = model->audio_memory(chunk(k.a0, k.a1), k.frame_num, nullptr).squeeze(0);
        if (std::min(all.size(0), k.r1) > k.r0) mem = all.slice(0, k.r0, std::min(all.size(0), k.r1));
      }
      // Drop audio no later call needs (the context of the next block).
      drop_audio_before(std::max<int64_t>(0, (u1 - ctx_u) * units.samples));
    }
    encoded_u = u1;
    if (mem.defined()) state->add_memory(mem);
    std::vector<float> out;
    const int64_t V = tmpl.numel();
    while (state->frames_done() < state->frames_ready()) {
      auto v = (state->step(true) + tmpl).contiguous();
      out.insert(out.end(), v.data_ptr<float>(), v.data_ptr<float>() + V);
      ++emitted;
    }
    return out;
  }

  AudioMode audio_mode() const { return model->config().dataset == Variant::BIWI ? AudioMode::BIWI : AudioMode::Vocaset; }

  void drop_audio_before(int64_t need_from) {
    if (need_from <= base) return;
    audio.erase(audio.begin(), audio.begin() + (need_from - base));
    base = need_from;
  }

  explicit Impl(const CodeTalkerConfig& c) : units(c) {}
  bool block_ready() const { return received >= (encoded_u + chunk_u + la_u) * units.samples + units.tail; }
};

Streamer::Streamer(CodeTalker model, const std::vector<float>& tmpl, const Style& style, const StreamOptions& o)
    : impl_(std::make_unique<Impl>(model->config())) {
  auto& s = *impl_;
  s.model = model;
  s.o = o;
  const auto& c = model->config();
  if (static_cast<int64_t>(tmpl.size()) != c.vertice_dim)
    throw Error("template has " + std::to_string(tmpl.size() / 3) + " vertices, the model expects " +
                std::to_string(c.vertice_dim / 3));
  if (o.chunk_s == 0 || o.context_s < 0)
    throw Error("stream: chunk must not be 0 (negative: the dataset's default), context not negative");
  const bool biwi = c.dataset == Variant::BIWI;
  const double chunk_s = o.chunk_s < 0 ? (biwi ? 0.2 : 0.1) : o.chunk_s;
  const double lookahead_s = o.lookahead_s < 0 ? (biwi ? 0.08 : 0.1) : o.lookahead_s;
  const double unit_s = static_cast<double>(s.units.samples) / 16000.0;
  auto to_units = [&](double sec) { return static_cast<int64_t>(std::floor(sec / unit_s + 1e-9)); };  // never above the asked latency
  s.chunk_u = std::max<int64_t>(1, to_units(chunk_s));
  s.la_u = to_units(lookahead_s);
  s.ctx_u = to_units(o.context_s);
  if (o.mode != Mode::Window && o.mode != Mode::Cached) throw Error("stream: the engine mode must be window or cached");
  s.tmpl = torch::tensor(tmpl);
  EngineOptions engine{o.mode, o.window, true, o.weights};
  engine.bf16_products = o.bf16_products;
  engine.int8_weights = o.int8_weights;
  if (!engine.weights) engine.weights = EngineWeights::prepare(model, o.mode == Mode::Cached, engine);
  s.o.weights = engine.weights;
  if (uses_bf16_products(engine)) s.bf16_weights = engine.weights->bf16();
  s.state = std::make_unique<DecoderState>(model, style, engine);
  if (o.encoder == StreamEncoder::Incremental) {
    Wav2Vec2Stream::Options eo;
    eo.mode = s.audio_mode();
    eo.context_rows = s.ctx_u * s.units.frames * s.units.rows_per_frame;
    eo.pos_kernel = s.o.weights->stream_pos_kernel();
    s.enc = std::make_unique<Wav2Vec2Stream>(model->audio_encoder, eo);
  }
}

Streamer::~Streamer() = default;

std::vector<float> Streamer::push(const float* samples, size_t n) {
  auto& s = *impl_;
  if (s.finished) throw Error("stream: push after finish");
  s.audio.insert(s.audio.end(), samples, samples + n);
  s.received += static_cast<int64_t>(n);
  std::vector<float> out;
  while (s.block_ready()) {
    auto f = s.encode(s.encoded_u, s.encoded_u + s.chunk_u, false);
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}

std::vector<float> Streamer::finish() {
  auto& s = *impl_;
  if (s.finished) return {};
  s.finished = true;
  if (s.model->frames_for_samples(s.received) <= 0) throw Error("stream: audio too short for one animation frame");
  const int64_t total = s.model->frames_for_samples(s.received);
  // Whole blocks still inside the audio, then the rest in one last call.
  std::vector<float> out;
  const int64_t total_u = (total + s.units.frames - 1) / s.units.frames;
  if (s.encoded_u < total_u) {
    auto f = s.encode(s.encoded_u, total_u, true);
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}

int64_t Streamer::frames_emitted() const { return impl_->emitted; }
int64_t Streamer::samples_received() const { return impl_->received; }
int64_t Streamer::vertex_dim() const { return impl_->tmpl.numel(); }
double Streamer::fps() const { return dataset_traits(impl_->model->config()).fps; }
double Streamer::latency_s() const {
  const auto& s = *impl_;
  return static_cast<double>((s.chunk_u + s.la_u) * s.units.samples + s.units.tail) / 16000.0;
}
double Streamer::chunk_s() const { return static_cast<double>(impl_->chunk_u * impl_->units.samples) / 16000.0; }
double Streamer::lookahead_s() const { return static_cast<double>(impl_->la_u * impl_->units.samples) / 16000.0; }
double Streamer::context_s() const { return static_cast<double>(impl_->ctx_u * impl_->units.samples) / 16000.0; }
int64_t Streamer::samples_needed_for(int64_t frame) const {
  const auto& s = *impl_;
  const int64_t block = frame / s.units.frames / s.chunk_u;  // the block holding the frame
  return ((block + 1) * s.chunk_u + s.la_u) * s.units.samples + s.units.tail;
}

}  // namespace codetalker::infer
