// The public API (codetalker.h) over the models and the engine: Animator = the loaded,
// immutable model with its derived weights; animate() and Stream = per-call state.
#include "codetalker/codetalker.h"

#include <torch/torch.h>

#include <cmath>

#include "codetalker/infer/engine.h"
#include "codetalker/infer/stream.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/config.h"
#include "codetalker/io/file.h"
#include "codetalker/models/load.h"
#include "codetalker/runtime.h"

namespace codetalker {

namespace {

// NaN or infinity in the speech or the face flows through every layer into NaN frames: refused
// here, the one place every caller (CLI, C API, Python, servers) passes through.
void check_finite_speech(const float* x, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(x[i]))
      throw Error("speech sample " + std::to_string(i) + " (at " + std::to_string(double(i) / 16000) + " s) is " +
                  (std::isnan(x[i]) ? "NaN" : "infinite") + ": the speech must be finite");
}

void check_finite_template(const float* v, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(v[i]))
      throw Error("template vertex " + std::to_string(i / 3) + (std::isnan(v[i]) ? " has a NaN" : " has an infinite") +
                  " coordinate: the face must be finite");
}

}  // namespace

struct Animator::Impl {
  io::Config cfg;
  CodeTalker model{nullptr};  // decoder regression
  CodeTalkerCE ce{nullptr};   // decoder ce
  SamplingOptions sampling;
  CodeTalkerConfig config;
  const data::DatasetTraits* traits = nullptr;
  std::vector<std::string> subjects;
  std::string dataset;
  infer::EngineOptions engine;

  Style style_of(const StyleChoice& s) const {
    if (!(s.weight >= 0 && s.weight <= 1))
      throw Error("style weight " + std::to_string(s.weight) + " is outside [0, 1]");
    Style style{condition_index(cfg, s.condition), std::nullopt, s.weight};
    if (!s.condition2.empty()) style.condition2 = condition_index(cfg, s.condition2);
    return style;
  }
  void check_mode(EngineMode mode, int64_t window, bool ce_decoder) const {
    if ((mode == EngineMode::Window || mode == EngineMode::Cached) && window < 1)
      throw Error(std::string(engine_mode_name(mode)) + " mode: the window must be at least 1 frame");
    if (ce_decoder && (mode == EngineMode::Window || mode == EngineMode::Cached))
      throw Error(std::string("--mode ") + engine_mode_name(mode) + " is not supported by decoder ce (" +
                  cfg.source() + "): its codes come from a classifier, not the regression engine; use --mode exact or reference");
  }
  void check_template(const float* tmpl, size_t n) const {
    if (static_cast<int64_t>(n) != config.vertice_dim)
      throw Error("template has " + std::to_string(n) + " values (" + std::to_string(n / 3) +
                  " vertices), the model expects " + std::to_string(config.vertice_dim / 3) + " vertices");
    check_finite_template(tmpl, n);
  }
  int64_t min_samples() const {
    // frames_for_samples is monotone: the smallest count with one frame, by bisection.
    int64_t lo = 1, hi = 16000;
    while (stage2_frames_for_samples(config, hi) <= 0) hi *= 2;
    while (lo < hi) {
      const int64_t mid = lo + (hi - lo) / 2;
      if (stage2_frames_for_samples(config, mid) > 0) hi = mid;
      else lo = mid + 1;
    }
    return lo;
  }
  // `source`: the file the speech came from ("" for samples handed in).
  void check_speech(size_t n, const std::string& source) const {
    if (stage2_frames_for_samples(config, static_cast<int64_t>(n)) > 0) return;
    const std::string what = "audio too short: " + std::to_string(n) +
                             " samples at 16 kHz give no animation frame (at least " + std::to_string(min_samples()) +
                             " needed)";
    if (source.empty()) throw Error(what);  // samples handed in: a bad argument, not a bad file
    throw FormatError(source, what);
  }
};

Animator::Animator(const AnimatorOptions& o) {
  auto impl = std::make_shared<Impl>();
  if (o.threads < 0) throw Error("threads must be 0 (keep the process setting) or positive");
  if (requested_threads(o.threads) > 0) configure_runtime(o.threads);  // else the process keeps its setting
  impl->cfg = io::Config::load(o.config);
  register_extra_keys(impl->cfg);
  impl->cfg.merge_overrides(o.overrides);
  impl->engine.mode = o.mode;
  const StageIIPaths paths{o.checkpoint, o.vqvae, o.wav2vec2};
  impl->sampling = {o.temperature, o.top_p, o.seed};
  impl->sampling.validate();
  impl->check_mode(o.mode, o.window, stage2_decoder(impl->cfg) == StageIIDecoder::CE);
  impl->engine.window = o.window;
  impl->engine.bf16_products = o.bf16_products;
  impl->engine.int8_weights = o.int8_weights;
  if (stage2_decoder(impl->cfg) == StageIIDecoder::CE) {
    impl->ce = load_codetalker_ce(impl->cfg, paths);
    impl->ce->eval();
    impl->config = impl->ce->config();
  } else {
    if (o.temperature != 0 || o.top_p != 1)
      throw Error("--temperature/--top-p sample code indices: only decoder ce has them (" + o.config +
                  " selects decoder regression)");
    impl->model = load_codetalker(impl->cfg, paths);
    impl->model->eval();
    impl->config = impl->model->config();
    // Derived once here, shared by every clip and stream; cached mode's copies (cached mode,
    // streams) now only for cached mode, else when a stream first needs them.
    if (o.mode != EngineMode::Reference)
      impl->engine.weights =
          infer::EngineWeights::prepare(impl->model, /*cached=*/o.mode == EngineMode::Cached, impl->engine);
  }
  // Animating never runs the stage-I encoder (only its decoder and codebook): its weights, read
  // in place from the mapped checkpoint, need not stay resident (VOCASET: ~260 MB).
  const VQAutoEncoder& vq = impl->model ? impl->model->autoencoder : impl->ce->autoencoder;
  for (const auto& t : vq->encoder->parameters())
    io::release_mapped_pages(t.data_ptr(), t.nbytes());
  impl->traits = &infer::dataset_traits(impl->config);
  impl->subjects = impl->cfg.get_string_list("train_subjects");
  impl->dataset = impl->cfg.get_string("dataset");
  impl_ = std::move(impl);
}

Animator Animator::with_mode(EngineMode mode, int64_t window) const {
  const Impl& m = *impl_;
  if (mode == m.engine.mode && (window == 0 || window == m.engine.window)) return *this;
  auto impl = std::make_shared<Impl>(m);  // module holders and derived weights are shared, not copied
  impl->check_mode(mode, window == 0 ? m.engine.window : window, static_cast<bool>(m.ce));
  impl->engine.mode = mode;
  if (window != 0) impl->engine.window = window;
  if (impl->model && mode != EngineMode::Reference && !impl->engine.weights)
    impl->engine.weights = infer::EngineWeights::prepare(impl->model, /*cached=*/true, impl->engine);
  return Animator(std::shared_ptr<const Impl>(std::move(impl)));
}

Animator::~Animator() = default;
Animator::Animator(const Animator&) = default;
Animator& Animator::operator=(const Animator&) = default;
Animator::Animator(Animator&&) noexcept = default;
Animator& Animator::operator=(Animator&&) noexcept = default;

const std::vector<std::string>& Animator::conditions() const { return impl_->subjects; }
int64_t Animator::vertex_dim() const { return impl_->config.vertice_dim; }
double Animator::fps() const { return impl_->traits->fps; }
const std::string& Animator::dataset() const { return impl_->dataset; }
EngineMode Animator::mode() const { return impl_->engine.mode; }

int64_t Animator::min_samples() const { return impl_->min_samples(); }

Animation Animator::animate(const float* speech, size_t n, const float* tmpl, size_t tmpl_n, const StyleChoice& s,
                            const ProgressFn& progress) const {
  const Impl& m = *impl_;
  m.check_template(tmpl, tmpl_n);
  m.check_speech(n, "");
  check_finite_speech(speech, n);
  const Style style = m.style_of(s);
  std::function<void(int64_t, int64_t)> on_frame;
  if (progress)
    on_frame = [&progress](int64_t done, int64_t total) {
      if (!progress(done, total)) throw Cancelled();
    };
  torch::NoGradGuard ng;
  std::vector<float> normalised = io::normalize_speech(speech, n);
  auto audio = torch::from_blob(normalised.data(), {1, static_cast<int64_t>(n)}, torch::kFloat);
  // Read only: predict adds the template to its output.
  auto t = torch::from_blob(const_cast<float*>(tmpl), {1, static_cast<int64_t>(tmpl_n)}, torch::kFloat);
  CodeTalker model = m.model;  // holders: the modules are shared, not copied
  CodeTalkerCE ce = m.ce;
  auto out = (ce ? ce->predict(audio, t, style, m.sampling, nullptr, on_frame)
                 : infer::predict(model, audio, t, style, m.engine, nullptr, on_frame))
                 .contiguous();
  Animation a;
  a.frames = out.size(0);
  a.vertex_dim = out.size(1);
  a.fps = fps();
  a.vertices.assign(out.data_ptr<float>(), out.data_ptr<float>() + out.numel());
  return a;
}

Animation Animator::animate(const std::vector<float>& speech, const std::vector<float>& tmpl, const StyleChoice& s,
                            const ProgressFn& progress) const {
  return animate(speech.data(), speech.size(), tmpl.data(), tmpl.size(), s, progress);
}

Animation Animator::animate_file(const std::string& path, const std::vector<float>& tmpl, const StyleChoice& s,
                                 const ProgressFn& progress) const {
  impl_->check_template(tmpl.data(), tmpl.size());  // before decoding a long file
  const std::vector<float> speech = load_audio(path);
  impl_->check_speech(speech.size(), path);
  return animate(speech, tmpl, s, progress);
}

// ---------------------------------------------------------------- Stream

struct Stream::Impl {
  std::shared_ptr<const Animator::Impl> model;  // keeps the model alive
  std::unique_ptr<infer::Streamer> streamer;  // refuses push after finish; finish again → no frames
};

Stream::Stream(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Stream::~Stream() = default;
Stream::Stream(Stream&&) noexcept = default;
Stream& Stream::operator=(Stream&&) noexcept = default;

Stream Animator::stream(const float* tmpl, size_t tmpl_n, const StyleChoice& s, const StreamSettings& settings) const {
  const Impl& m = *impl_;
  if (m.ce)
    throw Error("streaming does not support decoder ce (" + m.cfg.source() +
                "): its frames come from the non-causal stage-I decode of all codes; use animate");
  m.check_template(tmpl, tmpl_n);
  if (settings.mode != EngineMode::Window && settings.mode != EngineMode::Cached)
    throw Error(std::string("stream: mode ") + engine_mode_name(settings.mode) + " cannot stream (window or cached)");
  if (settings.window < 1) throw Error("stream: the window must be at least 1 frame");
  infer::StreamOptions so;
  so.window = settings.window;
  so.chunk_s = settings.chunk_s;
  so.lookahead_s = settings.lookahead_s;
  so.context_s = settings.context_s;
  so.mode = settings.mode;
  so.encoder = settings.window_encoder ? infer::StreamEncoder::Window : infer::StreamEncoder::Incremental;
  so.weights = m.engine.weights;  // null for a reference-mode Animator: the stream prepares its own
  so.bf16_products = m.engine.bf16_products;
  so.int8_weights = m.engine.int8_weights;
  auto impl = std::make_unique<Stream::Impl>();
  impl->model = impl_;
  impl->streamer = std::make_unique<infer::Streamer>(m.model, std::vector<float>(tmpl, tmpl + tmpl_n), m.style_of(s), so);
  return Stream(std::move(impl));
}

std::vector<float> Stream::push(const float* samples, size_t n) {
  check_finite_speech(samples, n);  // (sample indices within this push)
  return impl_->streamer->push(samples, n);
}
std::vector<float> Stream::finish() { return impl_->streamer->finish(); }

int64_t Stream::frames_emitted() const { return impl_->streamer->frames_emitted(); }
int64_t Stream::samples_received() const { return impl_->streamer->samples_received(); }
int64_t Stream::vertex_dim() const { return impl_->streamer->vertex_dim(); }
double Stream::fps() const { return impl_->streamer->fps(); }
double Stream::latency_s() const { return impl_->streamer->latency_s(); }
double Stream::chunk_s() const { return impl_->streamer->chunk_s(); }
double Stream::lookahead_s() const { return impl_->streamer->lookahead_s(); }

// ---------------------------------------------------------------- files

std::vector<float> load_audio(const std::string& path, double max_seconds) {
  return io::load_speech_16k(path, max_seconds).samples;
}

const char* version() { return CODETALKER_VERSION; }

}  // namespace codetalker
