#include "codetalker/eval/metrics.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>

#include "codetalker/data/traits.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

namespace fs = std::filesystem;

namespace codetalker::eval {

// ------------------------------------------------------------------ loading

void check_finite(const Motion& m, const std::string& name) {
  const size_t n = m.data.size();
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(m.data[i])) {
      const int64_t per_frame = m.vertices * 3;
      const int64_t t = static_cast<int64_t>(i) / per_frame, v = (static_cast<int64_t>(i) % per_frame) / 3;
      throw FormatError(name, std::string(std::isnan(m.data[i]) ? "NaN" : "infinite value") + " at frame " +
                                  std::to_string(t) + ", vertex " + std::to_string(v));
    }
  }
}

Motion load_motion(const std::string& path, int64_t expected_vertices, int64_t stride) {
  if (stride < 1) throw Error("load_motion: stride must be >= 1");
  io::Array a = io::read_npy(path);
  if (!io::dtype_is_float(a.dtype))
    throw FormatError(path, std::string("vertex sequence must be a float array, got ") + io::dtype_name(a.dtype));
  int64_t frames = 0, verts = 0;
  if (a.ndim() == 3 && a.shape[2] == 3) {
    frames = a.shape[0];
    verts = a.shape[1];
  } else if (a.ndim() == 2 && a.shape[1] % 3 == 0 && a.shape[1] > 3) {
    frames = a.shape[0];
    verts = a.shape[1] / 3;
  } else if (a.ndim() == 2 && a.shape[1] == 3) {  // one frame (V, 3)
    frames = 1;
    verts = a.shape[0];
  } else if (a.ndim() == 1 && a.shape[0] % 3 == 0) {
    frames = 1;
    verts = a.shape[0] / 3;
  } else {
    throw FormatError(path, "expected a vertex sequence of shape (T, V*3) or (T, V, 3), got " + a.shape_str());
  }
  if (frames == 0 || verts == 0) throw FormatError(path, "empty vertex sequence " + a.shape_str());
  if (expected_vertices > 0 && verts != expected_vertices)
    throw FormatError(path, "has " + std::to_string(verts) + " vertices per frame (shape " + a.shape_str() +
                                "), expected " + std::to_string(expected_vertices));
  std::vector<float> all = a.to_floats();
  Motion m;
  m.vertices = verts;
  m.frames = (frames + stride - 1) / stride;
  const int64_t per = verts * 3;
  if (stride == 1) {
    m.data = std::move(all);
  } else {
    m.data.resize(static_cast<size_t>(m.frames * per));
    for (int64_t t = 0; t < m.frames; ++t)
      std::copy_n(all.data() + t * stride * per, per, m.data.data() + t * per);
  }
  check_finite(m, path);
  return m;
}

// ------------------------------------------------------------------ kernels

namespace {

void check_same(const Motion& a, const Motion& b, const char* what) {
  if (a.frames != b.frames || a.vertices != b.vertices)
    throw Error(std::string(what) + ": sequences differ in shape (" + std::to_string(a.frames) + "x" +
                std::to_string(a.vertices) + " vs " + std::to_string(b.frames) + "x" + std::to_string(b.vertices) +
                ")");
}

inline double sq3(const float* a, const float* b) {
  double dx = double(a[0]) - b[0], dy = double(a[1]) - b[1], dz = double(a[2]) - b[2];
  return dx * dx + dy * dy + dz * dz;
}

Motion head(const Motion& m, int64_t frames) {
  Motion out;
  out.frames = frames;
  out.vertices = m.vertices;
  out.data.assign(m.data.begin(), m.data.begin() + frames * m.vertices * 3);
  return out;
}

}  // namespace

std::vector<double> lip_max_sq_error(const Motion& gt, const Motion& pred, const std::vector<int64_t>& lip) {
  check_same(gt, pred, "LVE");
  check_region(lip, gt.vertices, "lip region");
  std::vector<double> out(static_cast<size_t>(gt.frames));
  for (int64_t t = 0; t < gt.frames; ++t) {
    const float* g = gt.frame(t);
    const float* p = pred.frame(t);
    double mx = 0;
    for (int64_t v : lip) mx = std::max(mx, sq3(g + 3 * v, p + 3 * v));
    out[static_cast<size_t>(t)] = mx;
  }
  return out;
}

double upper_face_dynamics(const Motion& m, const std::vector<float>& template_v, const std::vector<int64_t>& upper) {
  if (static_cast<int64_t>(template_v.size()) != m.vertices * 3)
    throw Error("FDD: template has " + std::to_string(template_v.size() / 3) + " vertices, sequence " +
                std::to_string(m.vertices));
  check_region(upper, m.vertices, "upper-face region");
  std::vector<double> x(static_cast<size_t>(m.frames));
  double sum_std = 0;
  for (int64_t v : upper) {
    double mean = 0;
    for (int64_t t = 0; t < m.frames; ++t) {
      x[static_cast<size_t>(t)] = sq3(m.frame(t) + 3 * v, template_v.data() + 3 * v);
      mean += x[static_cast<size_t>(t)];
    }
    mean /= static_cast<double>(m.frames);
    double var = 0;
    for (double xi : x) var += (xi - mean) * (xi - mean);
    sum_std += std::sqrt(var / static_cast<double>(m.frames));
  }
  return sum_std / static_cast<double>(upper.size());
}

double displacement_roughness(const Motion& m, const std::vector<float>& template_v,
                              const std::vector<std::vector<int32_t>>& neighbours) {
  if (static_cast<int64_t>(template_v.size()) != m.vertices * 3 || static_cast<int64_t>(neighbours.size()) != m.vertices)
    throw Error("roughness: template / mesh of " + std::to_string(neighbours.size()) + " vertices, sequence " +
                std::to_string(m.vertices));
  double sum = 0;
  int64_t n = 0;
  for (int64_t t = 0; t < m.frames; ++t) {
    const float* f = m.frame(t);
    for (int64_t v = 0; v < m.vertices; ++v) {
      const auto& nb = neighbours[static_cast<size_t>(v)];
      if (nb.empty()) continue;
      double acc[3] = {0, 0, 0};
      for (int32_t u : nb)
        for (int k = 0; k < 3; ++k) acc[k] += f[3 * u + k] - template_v[3 * static_cast<size_t>(u) + k];
      double e = 0;
      for (int k = 0; k < 3; ++k) {
        const double d = f[3 * v + k] - template_v[3 * static_cast<size_t>(v) + k] - acc[k] / nb.size();
        e += d * d;
      }
      sum += std::sqrt(e);
      ++n;
    }
  }
  return n ? sum / static_cast<double>(n) : 0.0;
}

double mean_acceleration(const Motion& m) {
  if (m.frames < 3) return 0.0;
  double sum = 0;
  for (int64_t t = 1; t + 1 < m.frames; ++t) {
    const float *a = m.frame(t - 1), *b = m.frame(t), *c = m.frame(t + 1);
    for (int64_t v = 0; v < m.vertices; ++v) {
      double e = 0;
      for (int k = 0; k < 3; ++k) {
        const double d = double(c[3 * v + k]) - 2.0 * b[3 * v + k] + a[3 * v + k];
        e += d * d;
      }
      sum += std::sqrt(e);
    }
  }
  return sum / (static_cast<double>(m.frames - 2) * static_cast<double>(m.vertices));
}

std::vector<double> mean_vertex_error(const Motion& gt, const Motion& pred) {
  check_same(gt, pred, "MVE");
  std::vector<double> out(static_cast<size_t>(gt.frames));
  for (int64_t t = 0; t < gt.frames; ++t) {
    const float* g = gt.frame(t);
    const float* p = pred.frame(t);
    double s = 0;
    for (int64_t v = 0; v < gt.vertices; ++v) s += std::sqrt(sq3(g + 3 * v, p + 3 * v));
    out[static_cast<size_t>(t)] = s / static_cast<double>(gt.vertices);
  }
  return out;
}

double mean_frame_change(const Motion& m) {
  if (m.frames < 2) return 0.0;
  double sum = 0;
  for (int64_t t = 1; t < m.frames; ++t) {
    const float *a = m.frame(t - 1), *b = m.frame(t);
    for (int64_t v = 0; v < m.vertices; ++v) sum += std::sqrt(sq3(a + 3 * v, b + 3 * v));
  }
  return sum / (static_cast<double>(m.frames - 1) * static_cast<double>(m.vertices));
}

bool motionless(double pred_change, double gt_change) {
  return gt_change > 0 && pred_change < kMotionlessRatio * gt_change;
}

int64_t compared_frames(int64_t gt_frames, int64_t pred_frames, bool allow_mismatch, const std::string& pred_name,
                        int64_t shortfall) {
  if (pred_frames >= gt_frames) {
    if (pred_frames - gt_frames <= 1 || allow_mismatch) return gt_frames;
  } else if (gt_frames - pred_frames <= std::max<int64_t>(1, shortfall) || allow_mismatch) {
    return pred_frames;
  }
  throw FormatError(pred_name, "has " + std::to_string(pred_frames) + " frames, the ground truth " +
                                   std::to_string(gt_frames) +
                                   " (at the dataset's frame rate): further apart than the one frame the rule "
                                   "allows, so not the same clip at the same rate (pass --allow-length-mismatch to compare the shorter length)");
}

SequenceMetrics evaluate_sequence(const Motion& gt_in, const Motion& pred_in, const std::vector<float>& template_v,
                                  const std::vector<int64_t>& lip, const std::vector<int64_t>& upper,
                                  const std::string& pred_name, bool allow_length_mismatch) {
  if (pred_in.vertices != gt_in.vertices)
    throw FormatError(pred_name, "has " + std::to_string(pred_in.vertices) + " vertices per frame, ground truth " +
                                     std::to_string(gt_in.vertices));
  const int64_t n = compared_frames(gt_in.frames, pred_in.frames, allow_length_mismatch, pred_name);
  const Motion gt_cut = gt_in.frames == n ? Motion() : head(gt_in, n);
  const Motion pred_cut = pred_in.frames == n ? Motion() : head(pred_in, n);
  const Motion& gt = gt_in.frames == n ? gt_in : gt_cut;
  const Motion& pred = pred_in.frames == n ? pred_in : pred_cut;
  SequenceMetrics s;
  s.frames = n;
  s.gt_frames = gt_in.frames;
  s.pred_frames = pred_in.frames;
  for (double d : lip_max_sq_error(gt, pred, lip)) s.lve_sum += d;
  s.lve = s.lve_sum / static_cast<double>(s.frames);
  s.s_gt = upper_face_dynamics(gt, template_v, upper);
  s.s_pred = upper_face_dynamics(pred, template_v, upper);
  s.fdd = s.s_gt - s.s_pred;
  for (double d : mean_vertex_error(gt, pred)) s.mve_sum += d;
  s.mve = s.mve_sum / static_cast<double>(s.frames);
  s.gt_change = mean_frame_change(gt);
  s.pred_change = mean_frame_change(pred);
  return s;
}

Aggregate aggregate(const std::vector<SequenceMetrics>& seqs) {
  Aggregate a;
  double lve = 0, mve = 0, fdd = 0, gc = 0, pc = 0;
  for (const auto& s : seqs) {
    a.frames += s.frames;
    lve += s.lve_sum;
    mve += s.mve_sum;
    fdd += s.fdd;
    gc += s.gt_change * static_cast<double>(s.frames);
    pc += s.pred_change * static_cast<double>(s.frames);
  }
  a.sequences = static_cast<int64_t>(seqs.size());
  if (a.frames > 0) {
    a.lve = lve / static_cast<double>(a.frames);
    a.mve = mve / static_cast<double>(a.frames);
    a.gt_change = gc / static_cast<double>(a.frames);
    a.pred_change = pc / static_cast<double>(a.frames);
  }
  if (a.sequences > 0) a.fdd = fdd / static_cast<double>(a.sequences);
  return a;
}

// ------------------------------------------------------------------ naming

void parse_sentence_range(const std::string& s, int& lo, int& hi) {
  auto num = [&](const std::string& t) {
    if (t.empty() || t.size() > 6 || !std::all_of(t.begin(), t.end(), [](unsigned char c) { return std::isdigit(c); }))
      throw FormatError("--sentences", "expected N or N-M (e.g. 37-40), got '" + s + "'");
    return std::stoi(t);
  };
  size_t dash = s.find('-');
  if (dash == std::string::npos) {
    lo = hi = num(s);
  } else {
    lo = num(s.substr(0, dash));
    hi = num(s.substr(dash + 1));
  }
  if (lo > hi) throw FormatError("--sentences", "empty range '" + s + "'");
}

Dataset parse_dataset(const std::string& s) {
  std::string l = s;
  std::transform(l.begin(), l.end(), l.begin(), [](unsigned char c) { return std::tolower(c); });
  if (l == "vocaset" || l == "voca") return Dataset::Vocaset;
  if (l == "biwi") return Dataset::BIWI;
  if (l == "auto" || l.empty()) return Dataset::Auto;
  throw FormatError("--dataset", "expected vocaset, BIWI or auto, got '" + s + "'");
}

const char* dataset_name(Dataset d) {
  switch (d) {
    case Dataset::Vocaset: return "vocaset";
    case Dataset::BIWI: return "BIWI";
    default: return "auto";
  }
}

Dataset dataset_from_vertices(int64_t v) {
  const auto* t = data::dataset_traits_for_vertices(v);
  return !t ? Dataset::Auto : t == &data::biwi_traits() ? Dataset::BIWI : Dataset::Vocaset;
}

// ------------------------------------------------------------------ bench

std::string bench_eval(int64_t frames, int64_t vertices, int repeats) {
  std::mt19937 rng(7);
  std::normal_distribution<float> nd(0.f, 1e-3f);
  Motion gt, pred;
  gt.frames = pred.frames = frames;
  gt.vertices = pred.vertices = vertices;
  gt.data.resize(static_cast<size_t>(frames * vertices * 3));
  pred.data.resize(gt.data.size());
  for (auto& x : gt.data) x = nd(rng);
  for (size_t i = 0; i < pred.data.size(); ++i) pred.data[i] = gt.data[i] + nd(rng);
  std::vector<float> tmpl(static_cast<size_t>(vertices * 3), 0.f);
  std::vector<int64_t> all(static_cast<size_t>(vertices));
  for (int64_t i = 0; i < vertices; ++i) all[static_cast<size_t>(i)] = i;
  std::shuffle(all.begin(), all.end(), rng);
  const int64_t nl = std::min<int64_t>(4996, vertices), nu = std::min<int64_t>(7784, vertices);
  std::vector<int64_t> lip(all.begin(), all.begin() + nl), upper(all.begin(), all.begin() + nu);
  std::sort(lip.begin(), lip.end());
  std::sort(upper.begin(), upper.end());
  using clk = std::chrono::steady_clock;
  auto time = [&](auto&& fn) {
    double best = 1e30;
    for (int i = 0; i < repeats; ++i) {
      auto t0 = clk::now();
      fn();
      best = std::min(best, std::chrono::duration<double, std::milli>(clk::now() - t0).count());
    }
    return best;
  };
  volatile double sink = 0;
  double t_lve = time([&] { sink = sink + lip_max_sq_error(gt, pred, lip)[0]; });
  double t_fdd = time([&] { sink = sink + upper_face_dynamics(gt, tmpl, upper); });
  double t_mve = time([&] { sink = sink + mean_vertex_error(gt, pred)[0]; });
  double t_seq = time([&] { sink = sink + evaluate_sequence(gt, pred, tmpl, lip, upper).lve; });
  std::ostringstream o;
  o << "eval bench: " << frames << " frames x " << vertices << " vertices, lip " << nl << ", upper " << nu
    << " (best of " << repeats << ")\n";
  char line[160];
  auto row = [&](const char* name, double ms) {
    std::snprintf(line, sizeof line, "  %-34s %9.2f ms  %10.0f frames/s\n", name, ms, frames / (ms / 1e3));
    o << line;
  };
  row("LVE (lip max sq error)", t_lve);
  row("FDD dynamics (one sequence)", t_fdd);
  row("MVE (all vertices)", t_mve);
  row("evaluate_sequence (LVE+2xFDD+MVE)", t_seq);
  return o.str();
}

}  // namespace codetalker::eval
