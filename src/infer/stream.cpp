#include "codetalker/infer/stream.h"

#include <torch/torch.h>

#include <cmath>

#include "codetalker/infer/engine.h"
#include "codetalker/io/error.h"

namespace codetalker::infer {

struct Streamer::Impl {
  CodeTalker model{nullptr};
  StreamOptions o;
  bool biwi = false;
  int64_t unit_frames = 3, unit_samples = 1600;  // block granularity: VOCASET 3 frames / 0.1 s, BIWI 1 / 0.04 s
  int64_t chunk_u = 1, la_u = 2, ctx_u = 10;
  int64_t tail = 80;  // receptive field beyond the hop (400 − 320 samples for base)
  torch::Tensor tmpl;
  std::unique_ptr<DecoderState> state;
  std::vector<float> audio;  // samples from `base` on
  int64_t base = 0, received = 0;
  double sum = 0, sumsq = 0;
  int64_t encoded_u = 0;  // units whose memory rows are in the decoder
  int64_t emitted = 0;
  bool finished = false;

  int64_t frames_of_units(int64_t u) const { return u * unit_frames; }

  // Normalised copy of samples [a0, a1) with the statistics of everything received.
  torch::Tensor chunk(int64_t a0, int64_t a1) const {
    const double n = static_cast<double>(received);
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
    const int64_t ctx = std::min(ctx_u, u0);
    const int64_t a0 = (u0 - ctx) * unit_samples;
    int64_t a1, frame_num, keep;
    if (!last) {
      a1 = (u1 + la_u) * unit_samples + tail;
      frame_num = frames_of_units(ctx + (u1 - u0) + la_u);
      keep = frames_of_units(u1 - u0);
    } else {
      a1 = received;
      const int64_t total = model->frames_for_samples(received);
      keep = total - frames_of_units(u0);
      frame_num = total - frames_of_units(u0 - ctx);
    }
    std::vector<float> out;
    if (keep <= 0) return out;
    auto mem = model->audio_memory(chunk(a0, a1), frame_num, nullptr).squeeze(0);
    const int64_t per = biwi ? 2 : 1, r0 = frames_of_units(ctx) * per;
    const int64_t r1 = std::min(mem.size(0), r0 + keep * per);
    if (r1 > r0) state->add_memory(mem.slice(0, r0, r1));
    encoded_u = u1;
    // Drop audio no later call needs (the context of the next block).
    const int64_t need_from = std::max<int64_t>(0, (encoded_u - ctx_u) * unit_samples);
    if (need_from > base) {
      audio.erase(audio.begin(), audio.begin() + (need_from - base));
      base = need_from;
    }
    const int64_t V = tmpl.numel();
    while (state->frames_done() < state->frames_ready()) {
      auto v = (state->step(true) + tmpl).contiguous();
      out.insert(out.end(), v.data_ptr<float>(), v.data_ptr<float>() + V);
      ++emitted;
    }
    return out;
  }

  bool block_ready() const { return received >= (encoded_u + chunk_u + la_u) * unit_samples + tail; }
};

Streamer::Streamer(CodeTalker model, const std::vector<float>& tmpl, const Style& style, const StreamOptions& o)
    : impl_(std::make_unique<Impl>()) {
  auto& s = *impl_;
  s.model = model;
  s.o = o;
  const auto& c = model->config();
  if (static_cast<int64_t>(tmpl.size()) != c.vertice_dim)
    throw Error("template has " + std::to_string(tmpl.size() / 3) + " vertices, the model expects " +
                std::to_string(c.vertice_dim / 3));
  if (o.chunk_s <= 0 || o.lookahead_s < 0 || o.context_s < 0)
    throw Error("stream: chunk must be positive, look-ahead and context not negative");
  s.biwi = c.dataset == Variant::BIWI;
  s.unit_frames = s.biwi ? 1 : 3;
  s.unit_samples = s.biwi ? 640 : 1600;
  const double unit_s = static_cast<double>(s.unit_samples) / 16000.0;
  auto units = [&](double sec) { return static_cast<int64_t>(std::floor(sec / unit_s + 1e-9)); };  // never above the asked latency
  s.chunk_u = std::max<int64_t>(1, units(o.chunk_s));
  s.la_u = units(o.lookahead_s);
  s.ctx_u = units(o.context_s);
  s.tail = std::max<int64_t>(0, c.wav2vec2.receptive_field() - s.unit_samples / (s.biwi ? 2 : 5));
  s.tmpl = torch::tensor(tmpl);
  s.state = std::make_unique<DecoderState>(model, style, EngineOptions{Mode::Window, o.window});
}

Streamer::~Streamer() = default;

std::vector<float> Streamer::push(const float* samples, size_t n) {
  auto& s = *impl_;
  if (s.finished) throw Error("stream: push after finish");
  for (size_t i = 0; i < n; ++i) {
    s.sum += samples[i];
    s.sumsq += static_cast<double>(samples[i]) * samples[i];
  }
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
  const int64_t total_u = (total + s.unit_frames - 1) / s.unit_frames;
  if (s.encoded_u < total_u) {
    auto f = s.encode(s.encoded_u, total_u, true);
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}

int64_t Streamer::frames_emitted() const { return impl_->emitted; }
int64_t Streamer::samples_received() const { return impl_->received; }
int64_t Streamer::vertex_dim() const { return impl_->tmpl.numel(); }
double Streamer::fps() const { return impl_->biwi ? 25.0 : 30.0; }
double Streamer::latency_s() const {
  const auto& s = *impl_;
  return static_cast<double>((s.chunk_u + s.la_u) * s.unit_samples + s.tail) / 16000.0;
}
int64_t Streamer::samples_needed_for(int64_t frame) const {
  const auto& s = *impl_;
  const int64_t block = frame / s.unit_frames / s.chunk_u;  // the block holding the frame
  return ((block + 1) * s.chunk_u + s.la_u) * s.unit_samples + s.tail;
}

}  // namespace codetalker::infer
