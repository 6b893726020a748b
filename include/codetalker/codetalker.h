// codetalker: speech-driven 3D facial animation (CodeTalker, CVPR 2023).
//
// The public C++ API (the C API is codetalker_c.h, the Python module wraps
// this). No LibTorch types appear here. The split follows whisper.cpp /
// llama.cpp: a loaded model, immutable and shared, and a cheap per-clip or
// per-stream session.
//
//   auto model = codetalker::Animator({"config/vocaset/stage2.yaml", "stage2.pth.tar"});
//   codetalker::Face face = codetalker::load_face("face.ply");
//   auto speech = codetalker::load_audio("speech.m4a");
//   auto a = model.animate(speech.data(), speech.size(), face.vertices.data(), face.vertices.size(),
//                          {"FaceTalk_170728_03272_TA"});
//   // a.vertices: a.frames × a.vertex_dim floats at a.fps, template included
//
//   auto s = model.stream(face.vertices.data(), face.vertices.size(), {"FaceTalk_170728_03272_TA"});
//   for (each chunk of 16 kHz samples) frames = s.push(chunk, n);   // 0 or more frames
//   frames = s.finish();
//
// Thread safety: an Animator is immutable after construction; every const
// member may be called from any number of threads at once (each call has its
// own state), and Streams made from it may run in parallel, one thread per
// Stream. Errors are codetalker::Error (codetalker/io/error.h) with a message
// naming the file or value at fault.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/engine_mode.h"
#include "codetalker/io/error.h"

namespace codetalker {

struct AnimatorOptions {
  std::string config;      // stage-II config (released YAML layout)
  std::string checkpoint;  // stage-II checkpoint (.pth.tar)
  std::string vqvae;       // stage-I checkpoint ("" = the config's vqvae_pretrained_path)
  std::string wav2vec2;    // Hugging Face wav2vec2 folder for the architecture ("" = config / built-in base-960h)
  std::vector<std::string> overrides;  // KEY VALUE pairs applied to the config
  EngineMode mode = EngineMode::Exact;
  int64_t window = 32;  // EngineMode::Window / Cached: stage-I frames seen inside the loop
  // EngineMode::Cached (and streams): the speech encoder's and the final decode's matrix
  // products in bfloat16 where the CPU has AVX512-BF16 (false: float32); the loop's weights
  // read as int8 with a scale per row instead of half precision (docs/INFERENCE.md states both
  // deviations).
  bool bf16_products = true;
  bool int8_weights = false;
  // Configs with `decoder ce` (Table 3's classifier, docs/CE_DECODER.md): Exact and Reference both
  // run its KV-cached decoding (Window/Cached → Error). temperature 0 = greedy; > 0 samples
  // from the tempered top-p nucleus with a generator seeded by `seed`. Regression models: Error
  // unless temperature 0 and top_p 1.
  double temperature = 0.0;
  double top_p = 1.0;
  uint64_t seed = 0;
  // > 0: size of the BLAS thread pool (process-wide: configure_runtime in runtime.h);
  // 0 = keep the process's setting (one per core unless configured before).
  int threads = 0;
};

struct Animation {
  int64_t frames = 0;
  int64_t vertex_dim = 0;  // V*3
  double fps = 30;
  std::vector<float> vertices;  // frames × vertex_dim, template included
};

struct StyleChoice {
  std::string condition{};   // a training subject
  std::string condition2{};  // optional second subject for style interpolation
  double weight = 1.0;     // weight·e(condition) + (1−weight)·e(condition2), in [0, 1]
};

// Called after each animated frame with (frames done, frames in total); returning false
// cancels the call, which then throws Cancelled.
using ProgressFn = std::function<bool(int64_t done, int64_t total)>;

class Cancelled : public Error {
 public:
  Cancelled() : Error("cancelled") {}
};

// Streaming settings (codetalker/infer/stream.h has the algorithm and what differs from
// offline output). Algorithmic latency ≤ chunk_s + lookahead_s + 5 ms.
struct StreamSettings {
  int64_t window = 32;                  // stage-I frames seen inside the loop
  double chunk_s = -1;                  // audio per encoder call (rounded to 0.1 s VOCASET / 0.04 s BIWI); < 0: 0.1 s VOCASET, 0.2 s BIWI
  double lookahead_s = -1;              // future audio each call sees; < 0: 0.1 s VOCASET, 0.08 s BIWI
  double context_s = 1.0;               // past audio each call sees
  EngineMode mode = EngineMode::Cached;  // Cached or Window
  // The speech encoder: false = incremental (each sample encoded once; the default), true = the
  // earlier encoder that re-runs wav2vec2 over context + chunk + look-ahead for every chunk.
  bool window_encoder = false;
};

class Animator;

// One live speech stream. Not thread-safe: one thread at a time per Stream; streams of
// one Animator may run in parallel. Keeps its model alive.
class Stream {
 public:
  ~Stream();
  Stream(Stream&&) noexcept;
  Stream& operator=(Stream&&) noexcept;

  // 16 kHz mono samples of any count (normalised inside with the running statistics).
  // Returns the frames they determined: k × vertex_dim() floats, template added (k ≥ 0).
  // A NaN or infinite sample → Error, before any of the samples is taken.
  std::vector<float> push(const float* samples, size_t n);
  // End of speech: the remaining frames (in all, the offline frame count); audio shorter
  // than one frame → Error. Afterwards push → Error, finish → no frames.
  std::vector<float> finish();

  int64_t frames_emitted() const;
  int64_t samples_received() const;
  int64_t vertex_dim() const;
  double fps() const;
  double latency_s() const;  // algorithmic latency: audio in → frame out, before compute
  double chunk_s() const;    // the chunk and look-ahead in use (rounded; the dataset's defaults resolved)
  double lookahead_s() const;

 private:
  friend class Animator;
  struct Impl;
  explicit Stream(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// A loaded model: stage I + stage II + the speech encoder + the weights derived from
// them (folded feedback matrix, half-precision copies). Copies share the same model.
class Animator {
 public:
  explicit Animator(const AnimatorOptions& opts);  // loads every checkpoint; Error naming the file
  ~Animator();
  Animator(const Animator&);
  Animator& operator=(const Animator&);
  Animator(Animator&&) noexcept;
  Animator& operator=(Animator&&) noexcept;

  const std::vector<std::string>& conditions() const;  // training subjects usable as styles
  int64_t vertex_dim() const;                          // V*3
  double fps() const;                                  // 30 (VOCASET) or 25 (BIWI)
  const std::string& dataset() const;                  // "vocaset" or "BIWI" (the config's name)
  EngineMode mode() const;
  // Samples of 16 kHz speech needed for at least one frame.
  int64_t min_samples() const;
  // The same loaded model run in another engine mode (window 0 = keep this one's): shares
  // the weights, derives the half copies only when this Animator has none. Thread-safe.
  // Error where the decoder cannot run that mode (ce: exact and reference only).
  Animator with_mode(EngineMode mode, int64_t window = 0) const;

  // speech: n mono 16 kHz samples (normalised inside, not copied); tmpl: V*3 neutral-face
  // coordinates. Thread-safe. Errors: wrong template size, NaN or infinite speech samples or
  // template coordinates, unknown condition (the message lists the valid ones), weight outside
  // [0, 1], audio shorter than min_samples().
  Animation animate(const float* speech, size_t n, const float* tmpl, size_t tmpl_n, const StyleChoice& style,
                    const ProgressFn& progress = {}) const;
  Animation animate(const std::vector<float>& speech_16k, const std::vector<float>& tmpl, const StyleChoice& style,
                    const ProgressFn& progress = {}) const;
  // Any audio file load_audio reads.
  Animation animate_file(const std::string& audio_path, const std::vector<float>& tmpl, const StyleChoice& style,
                         const ProgressFn& progress = {}) const;

  // A streaming session on this model (regression decoder only; ce → Error; the template is
  // checked as animate's). Thread-safe.
  Stream stream(const float* tmpl, size_t tmpl_n, const StyleChoice& style, const StreamSettings& settings = {}) const;

  struct Impl;

 private:
  explicit Animator(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

// A neutral face: V*3 coordinates and, for meshes, triangles (3 indices each).
struct Face {
  std::vector<float> vertices;
  std::vector<int32_t> faces;
};
// .npy (V,3) or (V*3,), .ply or .obj mesh, or a templates .pkl with `subject` (required
// there; an error lists the subjects it has).
Face load_face(const std::string& path, const std::string& subject = "");

// Any audio people record: WAV/FLAC/OGG/MP3 (libsndfile), M4A/AAC, Opus/WebM and the audio
// track of MP4/MOV/MKV videos (FFmpeg); channels mixed down to mono by their mean,
// resampled to 16 kHz (soxr). Error names the file and what was tried, and refuses a WAV cut
// short (its header promising more than the file holds). max_seconds > 0: audio longer than
// that is refused, decoding stopping at the limit (0: the 2 h limit of io/audio.h).
std::vector<float> load_audio(const std::string& path, double max_seconds = 0);

const char* version();  // the library version ("0.1.0")

}  // namespace codetalker
