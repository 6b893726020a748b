// Streaming inference (issues 6, 21): audio chunks in, animation frames out as soon as they
// are determined.
//
// Audio is encoded in blocks of `chunk_s`: a block is encoded once `lookahead_s` of audio
// beyond it is there (wav2vec2 is bidirectional), and its rows become decoder memory. The
// decoder is the cached (or window) engine (codetalker/infer/engine.h). A frame is emitted
// right after its step: it is the frame the loop feeds back (the stage-I decode whose last row
// it is), plus the template.
//
// Encoders (StreamOptions::encoder):
//  * Incremental (default): models/wav2vec2_stream.h — each sample runs through the conv stack
//    once, each row through the transformer once per call it is in (its block's call, and as
//    look-ahead of earlier calls); the layers attend to cached keys/values of the last
//    `context_s` of committed rows. Cost per block ≈ (chunk + look-ahead) rows per layer.
//  * Window (issue 6's): every block re-runs the whole wav2vec2 over `context_s` of past
//    audio, the block and its look-ahead (≈ 13× the offline encoder's work at the defaults).
//
// Algorithmic latency (audio in → frame out, before compute) ≤ chunk_s + lookahead_s + 5 ms
// (the wav2vec2 receptive field beyond a hop). How the output differs from offline
// (`predict --mode cached` / `window`):
//  * audio normalisation (and, incremental, the first conv layer's GroupNorm) uses the
//    statistics of the audio up to the end of each block's look-ahead, so the frames do not
//    depend on how the audio is cut into push() calls;
//  * wav2vec2 sees a bounded past and look-ahead (attention, positional conv);
//  * VOCASET's 50→30 fps interpolation: incremental at the nominal ratio 5/3; window per call;
//  * the frames are the causal decodes of the loop, not the final decode over
//    windows centred on each frame (the offline output uses future codes).
// With context and look-ahead longer than the clip, pushing the whole clip and calling
// finish() reproduces the offline engine's fed-back frames (both encoders).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "codetalker/infer/engine.h"
#include "codetalker/models/codetalker.h"

namespace codetalker::infer {

enum class StreamEncoder { Incremental, Window };
StreamEncoder parse_stream_encoder(const std::string& name);  // "incremental" | "window"
const char* stream_encoder_name(StreamEncoder e);

struct StreamOptions {
  int64_t window = 32;       // stage-I frames seen inside the loop
  // Audio per encoder call and future audio each call sees, rounded down to whole units (0.1 s
  // VOCASET, 0.04 s BIWI). Negative (the default): the dataset's default, the least encoder work
  // per frame within 300 ms of latency (docs/INFERENCE.md): VOCASET 0.1 s and 0.1 s (205 ms),
  // BIWI 0.2 s and 0.08 s (285 ms; its 0.08 s and 0.16 s of before re-ran twice the rows).
  double chunk_s = -1;
  double lookahead_s = -1;
  double context_s = 1.0;    // past audio each call sees
  Mode mode = Mode::Cached;  // engine inside the loop: Cached (constant work per frame) or Window
  StreamEncoder encoder = StreamEncoder::Incremental;
  std::shared_ptr<const EngineWeights> weights = nullptr;  // the model's prepared weights (null = prepared here)
  bool bf16_products = true;  // cached mode: EngineOptions::bf16_products for the speech encoder
  bool int8_weights = false;  // cached mode: EngineOptions::int8_weights
};

class Streamer {
 public:
  // tmpl: V*3 neutral face; the model in eval mode.
  Streamer(CodeTalker model, const std::vector<float>& tmpl, const Style& style, const StreamOptions& opts = {});
  ~Streamer();

  // Raw 16 kHz samples (not normalised). Returns the frames determined by them:
  // k × vertex_dim() floats, template added (k may be 0).
  std::vector<float> push(const float* samples, size_t n);
  // End of speech: the remaining frames (total = the offline frame count).
  std::vector<float> finish();

  int64_t frames_emitted() const;
  int64_t samples_received() const;
  int64_t vertex_dim() const;
  double fps() const;
  double latency_s() const;  // algorithmic latency, as above
  // The chunk, look-ahead and context as rounded to whole audio units (seconds).
  double chunk_s() const;
  double lookahead_s() const;
  double context_s() const;
  // Samples that must have arrived before frame f can be emitted (finish() aside).
  int64_t samples_needed_for(int64_t frame) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::infer
