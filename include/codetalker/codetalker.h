// codetalker: speech-driven 3D facial animation (CodeTalker, CVPR 2023).
//
// The public entry point for applications: load a trained model once, then
// turn speech into per-frame vertex positions of a neutral face. No LibTorch
// types appear here; lower-level modules live under codetalker/models/.
//
//   codetalker::Animator anim({"config/vocaset/stage2.yaml", "stage2.pth.tar"});
//   auto a = anim.animate_file("speech.wav", template_xyz, "FaceTalk_170728_03272_TA");
//   // a.vertices: a.frames × a.vertex_dim floats at a.fps
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace codetalker {

// How predict runs (see codetalker/infer/engine.h): Exact = the released
// algorithm's outputs with the redundant work removed (default); Window = the
// stage-I decoder sees the last `window` frames inside the loop (linear time,
// approximate); Cached = like Window, each frame decoded once against cached
// keys/values of the last `window` frames (constant work per frame, fastest,
// approximate); Reference = the released algorithm as written (slow, for checks).
enum class EngineMode { Exact, Window, Cached, Reference };

struct AnimatorOptions {
  std::string config;      // stage-II config (released YAML layout)
  std::string checkpoint;  // stage-II checkpoint (.pth.tar)
  std::string vqvae;       // stage-I checkpoint ("" = the config's vqvae_pretrained_path)
  std::string wav2vec2;    // Hugging Face wav2vec2 folder for the architecture ("" = config / built-in base-960h)
  std::vector<std::string> overrides;  // KEY VALUE pairs applied to the config
  EngineMode mode = EngineMode::Exact;
  int64_t window = 32;  // EngineMode::Window / Cached: stage-I frames seen inside the loop
  // Configs with `decoder ce` (Table 3's classifier, docs/CE_DECODER.md): Exact and Reference both
  // run its KV-cached decoding (Window/Cached → Error). temperature 0 = greedy; > 0 samples
  // from the tempered top-p nucleus with a generator seeded by `seed`. Regression models: Error
  // unless temperature 0 and top_p 1.
  double temperature = 0.0;
  double top_p = 1.0;
  uint64_t seed = 0;
};

struct Animation {
  int64_t frames = 0;
  int64_t vertex_dim = 0;  // V*3
  double fps = 30;
  std::vector<float> vertices;  // frames × vertex_dim, template included
};

struct StyleChoice {
  std::string condition;   // a training subject
  std::string condition2;  // optional second subject for style interpolation
  double weight = 1.0;     // weight·e(condition) + (1−weight)·e(condition2)
};

class Animator {
 public:
  explicit Animator(const AnimatorOptions& opts);
  ~Animator();
  Animator(Animator&&) noexcept;
  Animator& operator=(Animator&&) noexcept;

  const std::vector<std::string>& conditions() const;  // training subjects usable as styles
  int64_t vertex_dim() const;
  double fps() const;  // 30 (VOCASET) or 25 (BIWI)
  const std::string& dataset() const;

  // speech: mono 16 kHz samples (normalised inside); tmpl: V*3 neutral-face coordinates.
  Animation animate(const std::vector<float>& speech_16k, const std::vector<float>& tmpl, const StyleChoice& style,
                    const std::function<void(int64_t, int64_t)>& on_frame = {}) const;
  // Any audio file io::read_audio reads (WAV/FLAC/MP3/OGG, M4A/AAC, Opus/WebM, a video's audio
  // track), resampled to 16 kHz.
  Animation animate_file(const std::string& wav, const std::vector<float>& tmpl, const StyleChoice& style,
                         const std::function<void(int64_t, int64_t)>& on_frame = {}) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker
