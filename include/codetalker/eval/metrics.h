// Quantitative evaluation as the released CodeTalker script computes it
// (docs/EVALUATION.md): LVE, FDD, plus MVE; and the stage-I reconstruction error.
//
// All sequences are (T, V*3) or (T, V, 3) float arrays in the dataset's units
// (BIWI/VOCASET: metres after the released preprocessing). Values are raw
// (unscaled); the paper multiplies LVE by 1e4 (BIWI) and FDD by 1e5.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "codetalker/data/dataset.h"

namespace codetalker::eval {

// A loaded vertex sequence: T frames of V vertices, xyz interleaved.
struct Motion {
  int64_t frames = 0, vertices = 0;
  std::vector<float> data;  // frames * vertices * 3
  const float* frame(int64_t t) const { return data.data() + t * vertices * 3; }
};

// Reads a .npy of shape (T, V*3), (T, V, 3) (or (V*3,)/(V,3) as one frame),
// keeping every `stride`-th frame (VOCASET ground truth is 60 fps: stride 2).
// Non-finite values, a wrong V (when expected_vertices > 0) or a bad shape
// are FormatErrors naming the file.
Motion load_motion(const std::string& path, int64_t expected_vertices = 0, int64_t stride = 1);
// Throws FormatError(name, ...) at the first NaN/Inf (naming frame and vertex).
void check_finite(const Motion& m, const std::string& name);

// ---- per-sequence building blocks (inputs must have equal T and V) ----

// Per frame: max over `lip` of the squared L2 distance gt-pred (no sqrt).
std::vector<double> lip_max_sq_error(const Motion& gt, const Motion& pred, const std::vector<int64_t>& lip);
// s = mean over `upper` of std over time (population) of ||M_t,v - template_v||^2.
double upper_face_dynamics(const Motion& m, const std::vector<float>& template_v, const std::vector<int64_t>& upper);
// Spatial roughness of the displacement d = M_t - template: the mean over frames
// and vertices (those with neighbours) of ||d_v - mean of d over v's neighbours||.
double displacement_roughness(const Motion& m, const std::vector<float>& template_v,
                              const std::vector<std::vector<int32_t>>& neighbours);
// Mean over frames 1..T-2 and all vertices of ||M_{t+1} - 2 M_t + M_{t-1}|| (0 when T < 3).
double mean_acceleration(const Motion& m);
// Per frame: mean over all vertices of ||gt - pred||.
std::vector<double> mean_vertex_error(const Motion& gt, const Motion& pred);
// Mean over frames 1..T-1 and all vertices of ||M_t - M_{t-1}|| (0 when T < 2): how much a
// sequence moves from frame to frame.
double mean_frame_change(const Motion& m);
// Predictions that move less than this fraction of the ground truth's frame-to-frame change
// are degenerate (a model that outputs a still face): reported as such, never as a result.
constexpr double kMotionlessRatio = 0.01;
bool motionless(double pred_change, double gt_change);

// The frame-count rule of every comparison (eval, eval --recon, ablate, lipdist; docs/EVALUATION.md):
// the released evaluation cuts the prediction to the ground-truth length, and a prediction
// one frame shorter is compared over its own frames (VOCASET: the ground truth keeps
// ceil(T60 / 2) frames of the 60 fps capture, the speech gives int(T50 / 50 * 30)). A
// difference of more than one frame means the two are not the same clip at the same frame
// rate: FormatError naming pred_name and both lengths, unless allow_mismatch (then the
// shorter length). A stage-I model with quant_factor P codes windows of 2^P frames and cuts
// its reconstruction to a multiple of that: `shortfall` = 2^P - 1 then (eval/manifest.h).
// Returns the number of frames to compare.
int64_t compared_frames(int64_t gt_frames, int64_t pred_frames, bool allow_mismatch, const std::string& pred_name,
                        int64_t shortfall = 1);

struct SequenceMetrics {
  std::string stem;       // ground-truth file stem, e.g. "F2_e37"
  std::string subject;    // "F2"
  std::string condition;  // training subject the prediction was conditioned on
  std::string pred_path;
  int64_t frames = 0;       // frames evaluated (compared_frames)
  int64_t gt_frames = 0;    // frames of the ground truth (after the dataset's stride)
  int64_t pred_frames = 0;  // frames in the prediction file before the cut
  double lve = 0;           // mean over this sequence's frames of the per-frame lip max
  double lve_sum = 0;       // sum of the per-frame lip max (for frame-weighted totals)
  double s_gt = 0, s_pred = 0, fdd = 0;  // fdd = s_gt - s_pred
  double mve = 0, mve_sum = 0;
  double gt_change = 0, pred_change = 0;  // mean_frame_change of both over the compared frames
};

// Evaluates one pair over compared_frames(...) frames (FormatError naming pred_name beyond
// the rule's one frame unless allow_length_mismatch).
SequenceMetrics evaluate_sequence(const Motion& gt, const Motion& pred, const std::vector<float>& template_v,
                                  const std::vector<int64_t>& lip, const std::vector<int64_t>& upper,
                                  const std::string& pred_name = "prediction", bool allow_length_mismatch = false);

struct Aggregate {
  int64_t frames = 0, sequences = 0;
  double lve = 0;  // frame-weighted: mean over all frames of all sequences
  double fdd = 0;  // mean over sequences of (s_gt - s_pred)
  double mve = 0;  // frame-weighted
  double gt_change = 0, pred_change = 0;  // frame-weighted mean_frame_change
  bool motionless() const { return eval::motionless(pred_change, gt_change); }
};
Aggregate aggregate(const std::vector<SequenceMetrics>& seqs);

enum class Dataset { Auto, Vocaset, BIWI };
Dataset parse_dataset(const std::string& s);  // "vocaset" / "BIWI" (any case) / "auto"
const char* dataset_name(Dataset d);
// Vocaset for 5023 vertices, BIWI for 23370, else Auto.
Dataset dataset_from_vertices(int64_t v);

// `codetalker test` writes <save_folder>/test.json (eval/manifest.h) beside its outputs:
// evaluate() and evaluate_recon() then take the dataset (its ground-truth stride), the
// ground-truth folder and templates (when not given), and the sequences and conditions to
// score from it. Without one, the dataset is `dataset`, else the ground truth's vertex count
// (5023 VOCASET, 23370 BIWI), else an Error: the stride is never guessed.
struct EvalOptions {
  std::string pred_dir, gt_dir;  // gt_dir "" = test.json's
  std::string templates;  // templates.pkl, or a folder of <subject>.ply/.obj
  std::string lip_region, upper_region;  // specs for read_region ("" = dataset default next to gt_dir)
  bool one_based = false;
  std::vector<std::string> subjects;  // empty: every subject in gt_dir
  int sentence_min = 0, sentence_max = 1 << 30;
  // "auto": what `test` wrote (test.json; without it: the sequence's own subject when that
  // file exists, else every condition found), "self", "all", or a training subject.
  std::string condition = "auto";
  bool allow_missing = false;
  bool allow_length_mismatch = false;  // compared_frames: cut any difference to the shorter
  Dataset dataset = Dataset::Auto;  // Vocaset: ground truth decimated [::2]
  std::function<void(int64_t done, int64_t total)> progress;
};

struct EvalResult {
  Dataset dataset = Dataset::Auto;
  std::string manifest;  // the test.json used ("" = none)
  std::string lip_region, upper_region;  // what was used
  int64_t lip_vertices = 0, upper_vertices = 0, gt_stride = 1;
  std::vector<SequenceMetrics> sequences;
  Aggregate total;
  std::map<std::string, Aggregate> per_subject, per_condition;
  std::vector<std::string> missing;  // expected prediction files not found (only with allow_missing)
};

// Runs the whole evaluation. Missing predictions are an Error listing every
// missing file unless allow_missing (then they are listed in the result).
// No ground truth matching the filters is an Error too.
EvalResult evaluate(const EvalOptions& opts);

// {"lve","fdd","mve","frames","sequences", "per_subject", "per_condition", "per_sequence", ...}
std::string eval_result_json(const EvalResult& r);
// The paper-unit table (LVE x1e-4 BIWI / x1e-5 VOCASET, FDD x1e-5) and raw values.
std::string format_eval_table(const EvalResult& r);

// ---- stage-I reconstruction error (supplement Table 2) ----

struct ReconSequence {
  std::string stem, pred_path;
  int64_t gt_frames = 0, pred_frames = 0, frames = 0;  // frames = compared_frames(gt, pred)
  double l1 = 0;   // mean |pred - gt| over frames * V * 3 coordinates (the stage-I training loss)
  double mse = 0;  // mean (pred - gt)^2 over frames * V * 3 coordinates
  double l2 = 0;   // mean over frames * V of ||pred_v - gt_v|| (Euclidean)
  double gt_change = 0, pred_change = 0;  // mean_frame_change over the compared frames
};
struct ReconResult {
  Dataset dataset = Dataset::Auto;
  int64_t gt_stride = 1;
  std::string manifest;  // the test.json used ("" = none)
  std::vector<ReconSequence> sequences;
  int64_t frames = 0;
  double l1 = 0, mse = 0, l2 = 0;  // frame-weighted over all sequences
  double gt_change = 0, pred_change = 0;  // frame-weighted
  std::vector<std::string> missing;
};
struct ReconOptions {
  std::string pred_dir;  // a stage-I `test` save folder (its npy/ subfolder) or a folder of <stem>.npy
  std::string gt_dir;    // "" = test.json's
  std::vector<std::string> subjects;
  int sentence_min = 0, sentence_max = 1 << 30;
  bool allow_missing = false;
  bool allow_length_mismatch = false;
  Dataset dataset = Dataset::Auto;
  std::function<void(int64_t done, int64_t total)> progress;
};
ReconResult evaluate_recon(const ReconOptions& opts);
std::string recon_result_json(const ReconResult& r);
std::string format_recon_table(const ReconResult& r);

// ---- naming helpers (the dataset layout) ----
// subject_of / sentence_of: the datasets' naming rules, shared with the loader.
using data::sentence_of;
using data::subject_of;
// "37-40" or "37" -> [min, max]; FormatError("--sentences", ...) otherwise.
void parse_sentence_range(const std::string& s, int& lo, int& hi);

// Times the metric kernels on synthetic BIWI-sized data; returns a small table.
std::string bench_eval(int64_t frames = 100, int64_t vertices = 23370, int repeats = 3);

}  // namespace codetalker::eval
