// Incremental wav2vec2 for streaming (issue 21): each piece of audio runs through the
// model once, instead of re-encoding a window of past audio around every chunk. It reads the
// weights of a Wav2Vec2Model in place (nothing copied) and computes CodeTalker's forward
// piece by piece:
//  * conv feature extractor: every conv layer keeps the tail of its input that its next outputs
//    still need and computes only the new outputs. The first layer's GroupNorm (one group per
//    channel, over the whole clip in the offline model) uses running per-channel statistics of
//    the conv-0 outputs fed so far. It runs on the raw samples: the per-clip audio
//    normalisation (x − m)/s then cancels out of the GroupNorm except through its eps, which
//    becomes eps·s² with the running variance s² of the samples fed so far
//    ((z − mean z)/√(var z + eps) of z = (conv(x) − m·Σw)/s is (conv(x) − mean)/√(var + eps·s²)).
//    (Models with feat_extract_norm "layer" normalise each sample once, as it is fed, with the
//    running mean/variance.)
//  * VOCASET's 50 → 30 fps linear interpolation at the nominal ratio 5/3 (row i at 50 Hz
//    position 5i/3); offline stretches it to (T50 − 1)/(T − 1) so the clip's last row lands on
//    its last frame, which needs the clip's length: a stream that encodes the whole clip in its
//    final call (nothing committed before) uses the offline interpolation. BIWI: 50 Hz rows as
//    they are (the offline even cut = the stream's row count).
//  * feature projection per new row (these rows are final when fed);
//  * positional conv embedding (kernel K, needs K/2 rows either side) over the rows there: past
//    rows kept, the rows of the call, zeros beyond the last row fed (a window edge);
//  * each transformer layer attends to the keys/values it cached for the last `context_rows`
//    committed rows plus the call's rows. A call (encode) runs the rows not yet committed
//    (the chunk and its look-ahead), commits the first `commit` of them (their keys/values are
//    cached) and returns their last hidden states; the rest are provisional and run again at
//    the next call, when more audio is there.
// With the whole clip fed before the first encode and no row committed (finish() only), the
// rows equal the offline encoder's up to float rounding (tested).
#pragma once

#include <torch/types.h>

#include <memory>

#include "codetalker/models/wav2vec2.h"

namespace codetalker {

class Wav2Vec2Stream {
 public:
  // Statistics for the first conv layer's GroupNorm instead of the running ones (tests, or a
  // speaker whose statistics are known): per channel mean and (biased) variance of the conv-0
  // outputs of the unnormalised audio, and the variance of the unnormalised samples.
  struct GroupNormStats {
    torch::Tensor mean, var;  // (conv_dim[0]) double
    double audio_var = 0;
  };
  struct Options {
    AudioMode mode = AudioMode::Vocaset;
    int64_t context_rows = 30;  // committed rows each layer's attention keeps
    torch::Tensor pos_kernel;   // model->positional_kernel(), when shared by streams; undefined = made here
    std::shared_ptr<const GroupNormStats> fixed_stats;  // null = running statistics
  };
  // The model in eval mode (Error otherwise), float32 on the CPU.
  Wav2Vec2Stream(Wav2Vec2Model model, Options o);
  ~Wav2Vec2Stream();
  Wav2Vec2Stream(Wav2Vec2Stream&&) noexcept;
  Wav2Vec2Stream& operator=(Wav2Vec2Stream&&) noexcept;

  // Raw 16 kHz samples (not normalised): the conv stack, interpolation and projection run over
  // them. The result depends on where the audio is cut into feed() calls (the running
  // statistics are updated per call), so a caller that wants frames independent of its
  // input's pieces feeds at fixed sample positions (infer::Streamer feeds at block ends).
  void feed(const float* samples, int64_t n);
  int64_t samples_fed() const;
  int64_t conv_rows() const;       // 50 Hz conv-stack rows so far
  int64_t rows_available() const;  // projected rows: 30 fps (VOCASET) or 50 Hz (BIWI)
  int64_t rows_committed() const;

  // Runs rows [rows_committed(), rows_available()), commits the first `commit` of them and
  // returns their last hidden states (commit, hidden).
  torch::Tensor encode(int64_t commit);
  // End of the audio: runs and commits rows up to `total_rows` (the offline row count:
  // interpolated length VOCASET, even cut BIWI) and returns those not committed before.
  torch::Tensor finish(int64_t total_rows);

  // The 50 Hz conv features kept, (n, conv_dim[-1]) from row conv_rows() − n: all of them
  // until the first commit, then the last few the interpolation needs.
  torch::Tensor conv_features() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker
