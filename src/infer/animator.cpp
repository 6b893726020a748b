#include "codetalker/codetalker.h"

#include <torch/torch.h>

#include "codetalker/infer/engine.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/train/stage2.h"

namespace codetalker {

struct Animator::Impl {
  io::Config cfg;
  CodeTalker model{nullptr};  // decoder regression
  CodeTalkerCE ce{nullptr};   // decoder ce
  SamplingOptions sampling;
  CodeTalkerConfig config;
  std::vector<std::string> subjects;
  std::string dataset;
  infer::EngineOptions engine;
};

Animator::Animator(const AnimatorOptions& o) : impl_(std::make_unique<Impl>()) {
  impl_->cfg = io::Config::load(o.config);
  register_extra_keys(impl_->cfg);
  impl_->cfg.merge_overrides(o.overrides);
  impl_->engine.mode = o.mode == EngineMode::Window      ? infer::Mode::Window
                       : o.mode == EngineMode::Cached    ? infer::Mode::Cached
                       : o.mode == EngineMode::Reference ? infer::Mode::Reference
                                                         : infer::Mode::Exact;
  const StageIIPaths paths{o.checkpoint, o.vqvae, o.wav2vec2};
  impl_->sampling = {o.temperature, o.top_p, o.seed};
  impl_->sampling.validate();
  if (stage2_decoder(impl_->cfg) == StageIIDecoder::CE) {
    if (o.mode == EngineMode::Window || o.mode == EngineMode::Cached)
      throw Error(std::string("--mode ") + infer::mode_name(impl_->engine.mode) + " is not supported by decoder ce (" + o.config +
                  "): its codes come from a classifier, not the regression engine; use --mode exact or reference");
    impl_->ce = load_codetalker_ce(impl_->cfg, paths);
    impl_->ce->eval();
    impl_->config = impl_->ce->config();
  } else {
    if (o.temperature != 0 || o.top_p != 1)
      throw Error("--temperature/--top-p sample code indices: only decoder ce has them (" + o.config +
                  " selects decoder regression)");
    impl_->model = load_codetalker(impl_->cfg, paths);
    impl_->model->eval();
    impl_->config = impl_->model->config();
  }
  impl_->subjects = impl_->cfg.get_string_list("train_subjects");
  impl_->dataset = impl_->cfg.get_string("dataset");
  if ((o.mode == EngineMode::Window || o.mode == EngineMode::Cached) && o.window < 1)
    throw Error(std::string(infer::mode_name(impl_->engine.mode)) + " mode: the window must be at least 1 frame");
  impl_->engine.window = o.window;
}

Animator::~Animator() = default;
Animator::Animator(Animator&&) noexcept = default;
Animator& Animator::operator=(Animator&&) noexcept = default;

const std::vector<std::string>& Animator::conditions() const { return impl_->subjects; }
int64_t Animator::vertex_dim() const { return impl_->config.vertice_dim; }
double Animator::fps() const { return impl_->dataset == "BIWI" ? 25.0 : 30.0; }
const std::string& Animator::dataset() const { return impl_->dataset; }

Animation Animator::animate(const std::vector<float>& speech, const std::vector<float>& tmpl, const StyleChoice& s,
                            const std::function<void(int64_t, int64_t)>& on_frame) const {
  if (static_cast<int64_t>(tmpl.size()) != vertex_dim())
    throw Error("template has " + std::to_string(tmpl.size() / 3) + " vertices, the model expects " +
                std::to_string(vertex_dim() / 3));
  const int64_t frames = stage2_frames_for_samples(impl_->config, static_cast<int64_t>(speech.size()));
  if (frames <= 0)
    throw Error("audio too short: " + std::to_string(speech.size()) + " samples at 16 kHz give no animation frame");
  Style style{condition_index(impl_->cfg, s.condition), std::nullopt, s.weight};
  if (!s.condition2.empty()) style.condition2 = condition_index(impl_->cfg, s.condition2);
  torch::NoGradGuard ng;
  auto audio = torch::tensor(io::normalize_speech(speech)).unsqueeze(0);
  auto t = torch::tensor(tmpl).unsqueeze(0);
  auto out = (impl_->ce ? impl_->ce->predict(audio, t, style, impl_->sampling, nullptr, on_frame)
                        : infer::predict(impl_->model, audio, t, style, impl_->engine, nullptr, on_frame))
                 .contiguous();
  Animation a;
  a.frames = out.size(0);
  a.vertex_dim = out.size(1);
  a.fps = fps();
  a.vertices.assign(out.data_ptr<float>(), out.data_ptr<float>() + out.numel());
  return a;
}

Animation Animator::animate_file(const std::string& wav, const std::vector<float>& tmpl, const StyleChoice& s,
                                 const std::function<void(int64_t, int64_t)>& on_frame) const {
  return animate(io::load_speech_16k(wav).samples, tmpl, s, on_frame);
}

}  // namespace codetalker
