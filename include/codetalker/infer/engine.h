// Fast inference for stage II (issue 6). The released predict() re-runs the
// whole cross-modal decoder and the whole stage-I decoder over the prefix at
// every frame; the engine here keeps the same algorithm with the redundant work
// removed:
//  * cross-modal decoder: causal, so per-layer key/value caches give every
//    earlier row for free; the audio-memory keys/values are computed once, and
//    cross-attention looks only at the 1–2 audio steps the alignment mask allows;
//  * stage-I decoder (quant_factor 0: conv k5 + LeakyReLU + InstanceNorm over
//    time + bidirectional transformer): conv outputs are final once their
//    right neighbours exist (only the last 3 rows are recomputed), the
//    InstanceNorm statistics are running sums, layers 1..L-1 run over the
//    prefix, the last layer only for the last row (keys/values of all rows);
//  * the feedback `vertice_map ∘ vertice_map_reverse` is one folded F×D matrix
//    (the V*3 frame is formed only when asked for: traces, streaming).
// Exact mode = the released outputs (within the stage-II parity tolerance).
// Window mode = inside the loop the stage-I transformer sees only the last W
// frames (InstanceNorm statistics still of the whole prefix), and the final
// decode runs over overlapping windows of 2W frames, cross-faded; the
// cross-modal decoder attends to at most the last 600 frames (the released
// mask's length) and clips over 22 s are encoded in 10 s blocks with 2 s of
// context either side: time linear, memory flat in the clip length.
// Cached mode = window mode with each frame run through the stage-I transformer
// once, when it is new (normalised with the running statistics of that moment),
// attending to the keys/values cached for the last W frames: the loop's cost per
// frame is constant (one row per layer); the final decode is window mode's.
#pragma once

#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "codetalker/data/traits.h"
#include "codetalker/engine_mode.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/nn/bf16.h"

namespace codetalker::infer {

using Mode = EngineMode;

// The traits of the dataset a model is configured for (fps, audio rows per frame, units).
inline const data::DatasetTraits& dataset_traits(const CodeTalkerConfig& c) {
  return c.dataset == Variant::BIWI ? data::biwi_traits() : data::vocaset_traits();
}
inline Mode parse_mode(const std::string& name) { return parse_engine_mode(name); }
inline const char* mode_name(Mode m) { return engine_mode_name(m); }

class EngineWeights;

struct EngineOptions {
  Mode mode = Mode::Exact;
  int64_t window = 32;  // window/cached modes: stage-I frames seen inside the loop (final windows: 2W)
  // Cached mode on CPUs with AVX-512F or AVX2+F16C: the per-frame matrix-vector products read
  // half-precision copies of the weights (float32 accumulation): half the bytes per frame;
  // with int8_weights int8 copies with one scale per row instead: a quarter of the bytes
  // (deviation in docs/INFERENCE.md).
  bool half_weights = true;
  // The model's derived weights (EngineWeights::prepare), shared by every clip of a loaded
  // model; null = derived anew for this clip (once per process for one-clip commands).
  std::shared_ptr<const EngineWeights> weights = nullptr;
  // Cached mode on CPUs with AVX512-BF16: the speech encoder's, audio_feature_map's and the
  // final stage-I decode's matrix products in bfloat16 with float accumulation (nn/bf16.h;
  // deviation in docs/INFERENCE.md). The per-frame loop is unaffected (half_weights).
  bool bf16_products = true;
  bool int8_weights = false;
  // Exact and window modes on CPUs with AVX-512F: the stage-I re-decode's products read the
  // packed copies of EngineWeights::stage_one_packs() (same float32 products in another order;
  // the 8 s VOCASET loop 1.8x faster than through OpenBLAS here; off: the model's weights
  // through LibTorch).
  bool packed_products = true;
};

// Whether opts use the bfloat16 products (cached mode, asked for, and this CPU has them).
bool uses_bf16_products(const EngineOptions& opts);

// What the engine derives from a model's weights once: the folded feedback matrix
// vertice_map ∘ vertice_map_reverse and, for cached mode, half-precision copies of the
// per-frame matrices. Immutable after prepare(): one object may serve many DecoderStates on
// many threads. It holds references to the model's tensors: prepare again after moving the
// model to another device or changing its weights.
// The folded feedback matrix (Wm·Wr, Wm·br + bm) of vertice_map ∘ vertice_map_reverse:
// products in the weights' precision over blocks of kFoldBlock inner elements, summed in double
// (error bound in engine.cpp).
constexpr int64_t kFoldBlock = 512;
std::pair<torch::Tensor, torch::Tensor> folded_feedback(CodeTalker& model);

class EngineWeights {
 public:
  // cached: make cached mode's copies now (those `opts` ask for: the loop's in half precision
  // or int8, bfloat16, where this CPU has the kernels for them); without it they are made on
  // first use (loop_copies(), bf16()), so a model that only runs exact mode never pays for them.
  static std::shared_ptr<const EngineWeights> prepare(CodeTalker& model, bool cached = true,
                                                      const EngineOptions& opts = {});
  torch::Tensor fold_w, fold_b;  // (F, D), (F), in the model's dtype (folded_feedback)
  // A matrix as the cached loop's matrix-vector products read it (infer/gemv.h): half precision
  // (data kHalf), or int8 (data kChar) with one float scale per row (scale).
  struct LoopMatrix {
    torch::Tensor data, scale;
    bool defined() const { return data.defined(); }
  };
  // Per cross-decoder and stage-I layer the qkv, out, and two MLP matrices; feat_map, the
  // stage-I conv taps (5·D, D), linear_embedding, fold_w.
  struct LayerCopies {
    LoopMatrix qkv, o, w1, w2;
  };
  struct LoopCopies {
    std::vector<LayerCopies> cross, s1;
    LoopMatrix feat, conv, emb, fold;
  };
  // The loop's copies in half precision (int8 = false) or int8, each made once (thread-safe);
  // null where the kernels or the weights do not suit them (no AVX-512F/AVX2+F16C, not float32
  // on the CPU).
  const LoopCopies* loop_copies(bool int8) const;
  // The stage-I output projection (V·3, D) the same way, for the frames a stream emits at
  // every step (BIWI: 287 MB of float32 read per frame); made on first use, like loop_copies.
  const LoopMatrix* frame_copy(bool int8) const;
  // The speech encoder's positional conv kernel (weight norm applied) for incremental
  // streaming encoders (models/wav2vec2_stream.h), made once on first use (thread-safe).
  const torch::Tensor& stream_pos_kernel() const;
  // bfloat16 copies of the speech encoder's, audio_feature_map's and the stage-I decoder's
  // Linear weights (EngineOptions::bf16_products), made once on first use (thread-safe); null
  // where this CPU has no AVX512-BF16 or the model is not float32 on the CPU.
  const nn::Bf16Weights* bf16() const;
  // Exact and window modes: the stage-I decoder's linear_embedding and transformer matrices
  // packed for infer/gemv.h's packed_gemm (the re-decode over the prefix; VOCASET ~180 MB),
  // made once on first use (thread-safe). The originals' pages in a mapped checkpoint are given
  // back then (exact mode reads only the packed copies; anything else maps them again). Null
  // where this CPU has no AVX-512F or the model is not float32 on the CPU.
  struct PackedLayer {
    torch::Tensor qkv, o, w1, w2;
  };
  struct StageOnePacks {
    torch::Tensor emb;
    std::vector<PackedLayer> layers;
  };
  const StageOnePacks* stage_one_packs() const;
  const void* model_id = nullptr;  // the model's feat_map weight storage: a state of another model is refused

 private:
  CodeTalker model_{nullptr};
  mutable std::once_flag copies_once_[2], frame_once_[2], pos_once_, bf16_once_, packs_once_;
  mutable std::unique_ptr<StageOnePacks> packs_;
  mutable LoopMatrix frame_[2];  // half, int8
  mutable std::unique_ptr<nn::Bf16Weights> bf16_;
  mutable std::unique_ptr<LoopCopies> copies_[2];  // half, int8
  mutable torch::Tensor pos_kernel_;
};

struct EngineStats {
  double wav2vec2_s = 0;  // speech encoder + audio_feature_map
  double loop_s = 0;      // autoregressive loop
  double decode_s = 0;    // final stage-I decode
  double loop_flops = 0;  // matrix-product flops of the loop (engine modes; 0 for reference)
  int64_t frames = 0;
};

// The autoregressive state of one clip: decoder key/value caches, the decoder
// memory's keys/values and the stage-I prefix. Memory rows may arrive in pieces
// (streaming); step() runs the next frame once its audio rows are there.
class DecoderState {
 public:
  // mode Exact, Window or Cached (Reference has no state). The model must be in eval mode
  // and its stage-I config must have quant_factor 0 (else Error).
  DecoderState(CodeTalker model, const Style& style, const EngineOptions& opts);
  ~DecoderState();
  DecoderState(DecoderState&&) noexcept;
  DecoderState& operator=(DecoderState&&) noexcept;

  // Appends decoder-memory rows (k, F) or (1, k, F) = audio_feature_map outputs.
  void add_memory(const torch::Tensor& rows);
  int64_t memory_rows() const;
  int64_t frames_ready() const;  // frames whose aligned audio rows are present
  int64_t frames_done() const;
  // Runs frame frames_done(); returns the frame fed back (V*3 offsets, no
  // template) when want_frame, else an undefined tensor.
  torch::Tensor step(bool want_frame = false);

  // The stage-I decoder over every frame so far with the clip's InstanceNorm statistics →
  // offsets (T, V*3): decode_codes(…, Exact) of codes(), computed from the state's activations
  // (and the packed weights, where the engine has them).
  torch::Tensor decode_all();

  torch::Tensor codes() const;    // (1, C, T*H) straight-through codes, as the quantizer's z_q
  torch::Tensor feat() const;     // (1, T*H, C) quantizer input
  torch::Tensor indices() const;  // (T*H, 1) int64
  double flops() const;           // matrix-product flops so far

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Speech-encoder calls over blocks of audio (streaming; window and cached modes on
// long clips). Audio is cut in units: VOCASET 0.1 s = 3 frames, BIWI 0.04 s = 1
// frame = 2 memory rows.
struct AudioUnits {
  int64_t samples = 1600, frames = 3, rows_per_frame = 1;
  int64_t tail = 80;  // the encoder's receptive field beyond one hop (samples)
  explicit AudioUnits(const CodeTalkerConfig& c);
  // Encoding the frames of units [u0, u1) with `ctx` units of past and `la` of future audio
  // (last: up to the end of the `received` samples, `total_frames` frames): samples [a0, a1),
  // audio_memory(…, frame_num), then memory rows [r0, r1) belong to those frames.
  struct Call {
    int64_t a0 = 0, a1 = 0, frame_num = 0, r0 = 0, r1 = 0;
  };
  Call call(int64_t u0, int64_t u1, int64_t ctx, int64_t la, bool last, int64_t received, int64_t total_frames) const;
};

// Whether the engine supports this model (stage-I quant_factor 0).
bool engine_supports(const CodeTalkerConfig& c);

// Final stage-I decode of codes (1, C, T*H) → offsets (T, V*3): Exact = the
// model's decode; Window and Cached = windows of 2W frames at hop W with tent cross-fades
// (InstanceNorm statistics of the whole clip).
torch::Tensor decode_codes(CodeTalker& model, const torch::Tensor& codes, const EngineOptions& opts);

// predict() with the chosen engine: (T, V*3) with the template added. Reference
// calls CodeTalkerImpl::predict (the released algorithm). Models the engine does
// not support fall back to the reference path.
torch::Tensor predict(CodeTalker& model, const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& style,
                      const EngineOptions& opts, PredictTrace* trace = nullptr,
                      const std::function<void(int64_t, int64_t)>& on_frame = {}, EngineStats* stats = nullptr);

}  // namespace codetalker::infer
