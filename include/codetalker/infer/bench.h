// `codetalker bench`: the inference engine against the released algorithm,
// same process, same (random, full-size) weights.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "codetalker/infer/engine.h"
#include "codetalker/infer/stream.h"

namespace codetalker::infer {

struct BenchOptions {
  std::vector<std::string> configs;              // stage-II YAMLs (random weights, wav2vec2 base-960h)
  std::vector<double> clips = {2, 4, 8, 16, 60};  // seconds of audio
  std::vector<Mode> modes = {Mode::Reference, Mode::Exact, Mode::Window};
  double reference_max_s = 4;  // reference path only for clips up to this length
  double exact_max_s = 16;     // exact mode only up to this length
  int64_t window = 32;
  bool gpu = true;             // add CUDA rows when a GPU is available
  bool bf16 = true;            // cached mode: EngineOptions::bf16_products
  bool int8 = false;           // cached mode: EngineOptions::int8_weights
  bool quiet = false;
  uint64_t seed = 1;
  // Window sizes whose deviation from exact mode is reported for every clip exact mode runs on.
  std::vector<int64_t> deviation_windows;
};

// Deviation of window mode from exact mode in the units of docs/EVALUATION.md (squared L2
// distance per vertex, max over the lip vertices — all vertices when `lip` is empty).
struct Deviation {
  std::string mode;  // window or cached
  int64_t window = 0;
  double max_sq = 0;   // max over frames
  double mean_sq = 0;  // mean over frames (the LVE of window against exact)
};
Deviation lip_deviation(const torch::Tensor& exact, const torch::Tensor& window, const std::vector<int64_t>& lip);

struct BenchRow {
  std::string config, mode, device;
  double audio_s = 0;
  int64_t frames = 0;
  double wav2vec2_s = 0, loop_s = 0, decode_s = 0, total_s = 0, rtf = 0;
  double peak_rss_mb = 0;  // peak resident set during the row (VmHWM reset before it)
  double loop_gflops = 0;  // counted matrix-product flops of the loop / loop seconds (engine modes)
};

struct BenchReport {
  std::vector<BenchRow> rows;
  double matmul_gflops = 0;  // this machine: 1024² × 1024² float32 product
  std::vector<std::pair<std::string, double>> products;  // the engine's largest products, GFLOP/s
  struct DeviationRow {
    std::string config;
    double audio_s;
    Deviation d;
  };
  std::vector<DeviationRow> deviations;
};

// Runs and prints the table to `out` row by row.
BenchReport run_bench(const BenchOptions& opts, std::ostream& out);
// Component rows (random full-size weights): the stage-I autoencoders of the
// given stage-I configs (eval forward of a `frames`-frame clip, one AdamW
// training step; frames/s, peak RSS) and wav2vec2 base-960h (seconds per second
// of audio for each clip length, GFLOP/s against ~14 GFLOP per second of audio).
void run_component_bench(const std::vector<std::string>& stage1_configs, const std::vector<double>& w2v_clips,
                         int64_t frames, std::ostream& out);

// One JSON object per row (+ the matrix-product rates).
std::string bench_json(const BenchReport& r);

// The random full-size model of `config` that run_bench times (seeded; feat_map random
// instead of the released zero initialisation, which would make every code equal).
CodeTalker random_model(const std::string& config, uint64_t seed);

// That model saved as the released checkpoints are laid out, so `codetalker predict` can run on
// it: <dir>/<label>-seed<S>_stage1.pth.tar ({'state_dict': stage I}), ..._stage2.pth.tar
// (stage II without autoencoder.*, the wav2vec2 encoder included) and ..._template.npy (V, 3).
// Files already there (an earlier run, same label and seed) are reused.
struct RandomModelFiles {
  std::string config, label, stage1, stage2, tmpl, condition;  // condition: the first training subject
  uint64_t checkpoint_bytes = 0;                                // stage1 + stage2 file sizes
};
RandomModelFiles save_random_model(const std::string& config, const std::string& dir, uint64_t seed, bool quiet);

// `bench --whole-process`: `codetalker predict` as a child process (what a user runs once per
// clip), on the saved random model and a random clip per length: wall seconds, the child's peak
// RSS (wait4), and its load/predict split when it prints `--timings`.
struct WholeProcessOptions {
  std::vector<std::string> configs;
  std::vector<double> clips = {2, 8};
  std::string dir;                   // checkpoints, clips, logs (created; kept)
  std::string binary;                // the codetalker to run ("" = this executable); gets --timings
  std::vector<std::string> compare;  // other codetalker binaries on the same files (e.g. an older build), no --timings
  std::string mode = "exact";
  int repeats = 1;                   // per row: the fastest of this many runs
  bool quiet = false;
  uint64_t seed = 1;
};
struct WholeProcessRow {
  std::string binary, config, mode;
  double audio_s = 0, wall_s = 0, peak_rss_mb = 0;
  double load_s = -1, predict_s = -1;  // from --timings (-1: not printed)
  uint64_t checkpoint_bytes = 0;
};
std::vector<WholeProcessRow> run_whole_process_bench(const WholeProcessOptions& opts, std::ostream& out);
std::string whole_process_json(const std::vector<WholeProcessRow>& rows);

// `bench --stream`: a Streamer on the random full-size model fed a clip in chunks of
// `stream.chunk_s`. Each push is timed and feeding in real time is simulated: chunk i arrives
// when its audio has been spoken, a push starts when its chunk is there and the previous
// push is done. A frame's lag is when it is out minus its instant in the speech (f / fps), so
// the lags are what a live stream on this machine would see, without speaking the clip.
// A 1 s stream runs first, untimed (the weights' first touch), so rows are the steady state.
// Each row also states the deviation of the stream's frames from the offline cached engine's
// output on the same clip (lip_deviation over all vertices), unless `deviation` is off.
struct StreamBenchOptions {
  std::vector<std::string> configs;
  std::vector<double> clips = {12, 60};
  StreamOptions stream;
  std::vector<StreamEncoder> encoders = {StreamEncoder::Incremental};  // one row per encoder and clip
  bool deviation = true;
  bool quiet = false;
  uint64_t seed = 1;
};
struct LagSummary {
  double first = 0, last = 0, max = 0;  // seconds
  double growth() const { return last - first; }
};
// The simulation: push i's chunk arrives at arrival_s[i], takes compute_s[i] and emits frames[i]
// frames (in order, at `fps`).
LagSummary realtime_lag(const std::vector<double>& arrival_s, const std::vector<double>& compute_s,
                        const std::vector<int64_t>& frames, double fps);
struct StreamBenchRow {
  std::string config, mode, encoder;
  double audio_s = 0;
  int64_t frames = 0;                // emitted by the pushes (finish() excluded)
  double latency_s = 0;              // algorithmic (Streamer::latency_s)
  double compute_per_frame_ms = 0;   // the pushes' compute / frames
  double rtf = 0;                    // the pushes' compute / audio
  LagSummary lag;
  double chunk_s = 0, lookahead_s = 0, context_s = 0;  // as the stream rounded them
  bool has_deviation = false;
  Deviation deviation;  // frames (pushes and finish) against offline cached mode
};
std::vector<StreamBenchRow> run_stream_bench(const StreamBenchOptions& opts, std::ostream& out);

}  // namespace codetalker::infer
