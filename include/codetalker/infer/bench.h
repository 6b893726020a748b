// `codetalker bench`: the inference engine against the released algorithm,
// same process, same (random, full-size) weights.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "codetalker/infer/engine.h"

namespace codetalker::infer {

struct BenchOptions {
  std::vector<std::string> configs;              // stage-II YAMLs (random weights, wav2vec2 base-960h)
  std::vector<double> clips = {2, 4, 8, 16, 60};  // seconds of audio
  std::vector<Mode> modes = {Mode::Reference, Mode::Exact, Mode::Window};
  double reference_max_s = 4;  // reference path only for clips up to this length
  double exact_max_s = 16;     // exact mode only up to this length
  int64_t window = 32;
  bool gpu = true;             // add CUDA rows when a GPU is available
  bool quiet = false;
  uint64_t seed = 1;
  // Window sizes whose deviation from exact mode is reported for every clip exact mode runs on.
  std::vector<int64_t> deviation_windows;
};

// Deviation of window mode from exact mode in the units of SPEC §5 (squared L2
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

}  // namespace codetalker::infer
