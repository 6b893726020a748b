// Streaming inference (issue 6): audio chunks in, animation frames out as soon
// as they are determined.
//
// Audio is encoded in blocks of `chunk_s`; each wav2vec2 call sees the block
// plus `context_s` of past and `lookahead_s` of future audio (wav2vec2 is
// bidirectional), and its rows for the block become decoder memory. The
// decoder is the window engine (codetalker/infer/engine.h). A frame is emitted
// right after its step: it is the frame the loop feeds back (the stage-I decode
// whose last row it is), plus the template.
//
// Algorithmic latency (audio in → frame out, before compute) ≤ chunk_s +
// lookahead_s + 5 ms (the wav2vec2 receptive field beyond a hop); 0.1 + 0.2 s by
// default. How the output differs from offline (`predict --mode window`):
//  * audio normalisation uses the mean/variance of the audio up to the end of each
//    block's look-ahead (so the frames do not depend on how the audio is cut into pushes);
//  * wav2vec2 sees a bounded context (its GroupNorm and attention span one call);
//  * VOCASET's 50→30 fps interpolation runs per call (block-aligned, 0.1 s units);
//  * the frames are the causal decodes of the loop, not the final decode over
//    windows centred on each frame (the offline output uses future codes).
// With context and look-ahead longer than the clip, pushing the whole clip and
// calling finish() reproduces the offline window engine's fed-back frames.
#pragma once

#include <memory>
#include <vector>

#include "codetalker/infer/engine.h"
#include "codetalker/models/codetalker.h"

namespace codetalker::infer {

struct StreamOptions {
  int64_t window = 32;       // stage-I frames seen inside the loop
  double chunk_s = 0.1;      // audio per encoder call (rounded to 0.1 s VOCASET / 0.04 s BIWI units)
  double lookahead_s = 0.19;  // future audio each call sees (rounded down to units: 0.1 s VOCASET, 0.16 s BIWI)
  double context_s = 1.0;    // past audio each call sees
  Mode mode = Mode::Cached;  // engine inside the loop: Cached (constant work per frame) or Window
  std::shared_ptr<const EngineWeights> weights = nullptr;  // the model's prepared weights (null = prepared here)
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
  // Samples that must have arrived before frame f can be emitted (finish() aside).
  int64_t samples_needed_for(int64_t frame) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::infer
