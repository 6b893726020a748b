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

SequenceMetrics evaluate_sequence(const Motion& gt, const Motion& pred_in, const std::vector<float>& template_v,
                                  const std::vector<int64_t>& lip, const std::vector<int64_t>& upper,
                                  const std::string& pred_name) {
  if (pred_in.vertices != gt.vertices)
    throw FormatError(pred_name, "has " + std::to_string(pred_in.vertices) + " vertices per frame, ground truth " +
                                     std::to_string(gt.vertices));
  if (pred_in.frames < gt.frames)
    throw FormatError(pred_name, "has " + std::to_string(pred_in.frames) + " frames, fewer than the " +
                                     std::to_string(gt.frames) + " of the ground truth");
  const Motion cut = pred_in.frames == gt.frames ? Motion() : head(pred_in, gt.frames);
  const Motion& pred = pred_in.frames == gt.frames ? pred_in : cut;
  SequenceMetrics s;
  s.frames = gt.frames;
  s.pred_frames = pred_in.frames;
  for (double d : lip_max_sq_error(gt, pred, lip)) s.lve_sum += d;
  s.lve = s.lve_sum / static_cast<double>(s.frames);
  s.s_gt = upper_face_dynamics(gt, template_v, upper);
  s.s_pred = upper_face_dynamics(pred, template_v, upper);
  s.fdd = s.s_gt - s.s_pred;
  for (double d : mean_vertex_error(gt, pred)) s.mve_sum += d;
  s.mve = s.mve_sum / static_cast<double>(s.frames);
  return s;
}

Aggregate aggregate(const std::vector<SequenceMetrics>& seqs) {
  Aggregate a;
  double lve = 0, mve = 0, fdd = 0;
  for (const auto& s : seqs) {
    a.frames += s.frames;
    lve += s.lve_sum;
    mve += s.mve_sum;
    fdd += s.fdd;
  }
  a.sequences = static_cast<int64_t>(seqs.size());
  if (a.frames > 0) {
    a.lve = lve / static_cast<double>(a.frames);
    a.mve = mve / static_cast<double>(a.frames);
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

// ------------------------------------------------------------------ folder evaluation

namespace {

struct Stem {
  std::string stem, path;
};

// *.npy files of `dir` (sorted by stem), filtered by subject list and sentence range.
std::vector<Stem> list_npy(const std::string& dir, const std::vector<std::string>& subjects, int lo, int hi) {
  if (!fs::is_directory(dir)) throw FormatError(dir, "not a directory");
  std::set<std::string> want(subjects.begin(), subjects.end());
  std::vector<Stem> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file() || e.path().extension() != ".npy") continue;
    std::string stem = e.path().stem().string();
    if (!want.empty() && !want.count(subject_of(stem))) continue;
    int sent = sentence_of(stem);
    if (sent >= 0 ? (sent < lo || sent > hi) : (lo > 0 || hi < (1 << 30))) continue;
    out.push_back({stem, e.path().string()});
  }
  std::sort(out.begin(), out.end(), [](const Stem& a, const Stem& b) { return a.stem < b.stem; });
  return out;
}

void require_subjects(const std::vector<Stem>& files, const std::vector<std::string>& subjects,
                      const std::string& dir) {
  std::set<std::string> have;
  for (const auto& f : files) have.insert(subject_of(f.stem));
  std::string none;
  for (const auto& s : subjects)
    if (!have.count(s)) none += (none.empty() ? "" : " ") + s;
  if (!none.empty()) throw FormatError(dir, "no ground-truth .npy for subject(s) " + none + " in the sentence range");
}

std::map<std::string, std::vector<float>> load_templates(const std::string& spec, int64_t verts) {
  std::map<std::string, std::vector<float>> out;
  auto add = [&](const std::string& name, std::vector<float> v, const std::string& src) {
    if (static_cast<int64_t>(v.size()) != verts * 3)
      throw FormatError(src, "template '" + name + "' has " + std::to_string(v.size() / 3) + " vertices, expected " +
                                 std::to_string(verts));
    for (float f : v)
      if (!std::isfinite(f)) throw FormatError(src, "template '" + name + "' holds a NaN/Inf");
    out[name] = std::move(v);
  };
  if (fs::is_directory(spec)) {
    for (const auto& e : fs::directory_iterator(spec)) {
      std::string ext = e.path().extension().string();
      if (ext != ".ply" && ext != ".obj") continue;
      add(e.path().stem().string(), io::read_mesh(e.path().string()).vertices, e.path().string());
    }
    if (out.empty()) throw FormatError(spec, "no <subject>.ply / .obj templates in this folder");
  } else {
    if (!fs::exists(spec)) throw FormatError(spec, "templates file does not exist");
    for (auto& kv : io::pickle::load_array_dict(spec)) {
      const io::Array& a = kv.second;
      if (!io::dtype_is_float(a.dtype)) throw FormatError(spec, "template '" + kv.first + "' is not a float array");
      add(kv.first, a.to_floats(), spec);
    }
  }
  return out;
}

const std::vector<float>& template_for(const std::map<std::string, std::vector<float>>& t, const std::string& subject,
                                       const std::string& src) {
  auto it = t.find(subject);
  if (it == t.end()) throw FormatError(src, "no template for subject '" + subject + "'");
  return it->second;
}

// The dataset root: the folder holding vertices_npy/ (the ground-truth folder's parent).
fs::path data_root(const std::string& gt_dir) {
  fs::path g = fs::path(gt_dir).lexically_normal();
  if (g.filename().empty()) g = g.parent_path();
  return g.parent_path();
}

std::string default_region(const std::string& gt_dir, const char* file, const char* flag, const char* what) {
  fs::path p = data_root(gt_dir) / "regions" / file;
  if (!fs::exists(p))
    throw Error(std::string("no ") + flag + " given and the default " + p.string() + " does not exist; pass " + flag +
                " with the " + what + " (a .txt index list such as CodeTalker's BIWI/regions/" + file +
                ", a .npy index array, or FLAME_masks.pkl:KEY)");
  return p.string();
}

std::string join_missing(const std::vector<std::string>& m) {
  std::string s;
  for (const auto& x : m) s += "\n  " + x;
  return s;
}

}  // namespace

EvalResult evaluate(const EvalOptions& o) {
  std::vector<Stem> gts = list_npy(o.gt_dir, o.subjects, o.sentence_min, o.sentence_max);
  if (gts.empty()) throw FormatError(o.gt_dir, "no ground-truth .npy files match the subjects/sentences");
  require_subjects(gts, o.subjects, o.gt_dir);
  if (!fs::is_directory(o.pred_dir)) throw FormatError(o.pred_dir, "prediction folder does not exist");

  EvalResult r;
  // Vertex count from the first ground truth; dataset from it unless given.
  io::Array first = io::read_npy(gts[0].path);
  int64_t verts = first.ndim() == 3 ? first.shape[1] : (first.ndim() == 2 ? first.shape[1] / 3 : 0);
  r.dataset = o.dataset == Dataset::Auto ? dataset_from_vertices(verts) : o.dataset;
  r.gt_stride = r.dataset == Dataset::Vocaset ? 2 : 1;

  // Which prediction files to evaluate, before any heavy work.
  struct Job {
    const Stem* gt;
    std::string condition, pred;
  };
  std::vector<Job> jobs;
  for (const Stem& g : gts) {
    std::string subject = subject_of(g.stem);
    if (o.condition == "all") {
      const std::string prefix = g.stem + "_condition_";
      std::vector<Job> found;
      for (const auto& e : fs::directory_iterator(o.pred_dir)) {
        std::string name = e.path().filename().string();
        if (name.size() > prefix.size() + 4 && name.compare(0, prefix.size(), prefix) == 0 &&
            e.path().extension() == ".npy")
          found.push_back({&g, e.path().stem().string().substr(prefix.size()), e.path().string()});
      }
      std::sort(found.begin(), found.end(), [](const Job& a, const Job& b) { return a.condition < b.condition; });
      if (found.empty()) r.missing.push_back((fs::path(o.pred_dir) / (prefix + "*.npy")).string());
      jobs.insert(jobs.end(), found.begin(), found.end());
    } else {
      std::string cond = o.condition == "self" ? subject : o.condition;
      std::string p = (fs::path(o.pred_dir) / (g.stem + "_condition_" + cond + ".npy")).string();
      if (fs::exists(p))
        jobs.push_back({&g, cond, p});
      else
        r.missing.push_back(p);
    }
  }
  if (!r.missing.empty() && !o.allow_missing)
    throw Error(std::to_string(r.missing.size()) + " of " + std::to_string(gts.size()) +
                " ground-truth sequences have no prediction (pass --allow-missing to evaluate the rest):" +
                join_missing(r.missing));
  if (jobs.empty()) throw Error("no predictions to evaluate in " + o.pred_dir);

  r.lip_region = o.lip_region.empty() ? default_region(o.gt_dir, "lve.txt", "--lip-region", "lip vertices (LVE)")
                                      : o.lip_region;
  r.upper_region = o.upper_region.empty()
                       ? default_region(o.gt_dir, "fdd.txt", "--upper-region", "upper-face vertices (FDD)")
                       : o.upper_region;
  std::vector<int64_t> lip = read_region(r.lip_region, o.one_based, verts);
  std::vector<int64_t> upper = read_region(r.upper_region, o.one_based, verts);
  r.lip_vertices = static_cast<int64_t>(lip.size());
  r.upper_vertices = static_cast<int64_t>(upper.size());
  std::string tsrc = o.templates.empty() ? (data_root(o.gt_dir) / "templates.pkl").string() : o.templates;
  auto templates = load_templates(tsrc, verts);

  const Stem* loaded_for = nullptr;
  Motion gt;
  int64_t done = 0;
  for (const Job& j : jobs) {
    if (o.progress) o.progress(done, static_cast<int64_t>(jobs.size()));
    if (loaded_for != j.gt) {
      gt = load_motion(j.gt->path, verts, r.gt_stride);
      loaded_for = j.gt;
    }
    const std::string subject = subject_of(j.gt->stem);
    Motion pred = load_motion(j.pred, verts, 1);
    SequenceMetrics s = evaluate_sequence(gt, pred, template_for(templates, subject, tsrc), lip, upper, j.pred);
    s.stem = j.gt->stem;
    s.subject = subject;
    s.condition = j.condition;
    s.pred_path = j.pred;
    r.sequences.push_back(std::move(s));
    ++done;
  }
  if (o.progress) o.progress(done, static_cast<int64_t>(jobs.size()));
  r.total = aggregate(r.sequences);
  std::map<std::string, std::vector<SequenceMetrics>> by_subject, by_condition;
  for (const auto& s : r.sequences) {
    by_subject[s.subject].push_back(s);
    by_condition[s.condition].push_back(s);
  }
  for (const auto& kv : by_subject) r.per_subject[kv.first] = aggregate(kv.second);
  for (const auto& kv : by_condition) r.per_condition[kv.first] = aggregate(kv.second);
  return r;
}

namespace {

nlohmann::json agg_json(const Aggregate& a) {
  return {{"lve", a.lve}, {"fdd", a.fdd}, {"mve", a.mve}, {"frames", a.frames}, {"sequences", a.sequences}};
}

double lve_scale(Dataset d) { return d == Dataset::BIWI ? 1e4 : 1e5; }

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

std::string eval_result_json(const EvalResult& r) {
  nlohmann::json j = agg_json(r.total);
  j["dataset"] = dataset_name(r.dataset);
  j["units"] = "raw, dataset units (unscaled)";
  j["definitions"] = {
      {"lve", "mean over all frames of all sequences of max over lip vertices of squared L2 distance (no sqrt)"},
      {"fdd", "mean over sequences of s_gt - s_pred, s = mean over upper-face vertices of std over time "
              "(population) of the squared L2 norm of (vertex - template)"},
      {"mve", "mean over all frames and all vertices of the L2 distance"}};
  j["lip_region"] = r.lip_region;
  j["upper_region"] = r.upper_region;
  j["lip_vertices"] = r.lip_vertices;
  j["upper_vertices"] = r.upper_vertices;
  j["gt_stride"] = r.gt_stride;
  j["missing"] = r.missing;
  nlohmann::json ps = nlohmann::json::object(), pc = nlohmann::json::object(), seq = nlohmann::json::array();
  for (const auto& kv : r.per_subject) ps[kv.first] = agg_json(kv.second);
  for (const auto& kv : r.per_condition) pc[kv.first] = agg_json(kv.second);
  for (const auto& s : r.sequences)
    seq.push_back({{"stem", s.stem}, {"subject", s.subject}, {"condition", s.condition}, {"prediction", s.pred_path},
                   {"frames", s.frames}, {"pred_frames", s.pred_frames}, {"lve", s.lve}, {"fdd", s.fdd},
                   {"s_gt", s.s_gt}, {"s_pred", s.s_pred}, {"mve", s.mve}});
  j["per_subject"] = ps;
  j["per_condition"] = pc;
  j["per_sequence"] = seq;
  return j.dump(2) + "\n";
}

std::string format_eval_table(const EvalResult& r) {
  const double ls = lve_scale(r.dataset), fs_ = 1e5;
  const std::string lu = r.dataset == Dataset::BIWI ? "x1e-4" : "x1e-5";
  std::ostringstream o;
  o << "dataset " << dataset_name(r.dataset) << ": " << r.total.sequences << " sequences, " << r.total.frames
    << " frames; lip region " << r.lip_vertices << " vertices, upper face " << r.upper_vertices << " vertices\n";
  if (!r.missing.empty()) o << "skipped " << r.missing.size() << " ground-truth sequences without a prediction\n";
  char line[256];
  std::snprintf(line, sizeof line, "%-28s %8s %12s %12s %12s\n", "", "seqs", ("LVE " + lu).c_str(), "FDD x1e-5",
                "MVE");
  o << line;
  auto row = [&](const std::string& name, const Aggregate& a) {
    std::snprintf(line, sizeof line, "%-28s %8lld %12.4f %12.4f %12.4e\n", name.c_str(),
                  static_cast<long long>(a.sequences), a.lve * ls, a.fdd * fs_, a.mve);
    o << line;
  };
  for (const auto& kv : r.per_subject) row("subject " + kv.first, kv.second);
  bool cross = std::any_of(r.sequences.begin(), r.sequences.end(),
                           [](const SequenceMetrics& s) { return s.condition != s.subject; });
  if (cross)
    for (const auto& kv : r.per_condition) row("condition " + kv.first, kv.second);
  row("all", r.total);
  o << "raw: LVE " << fmt("%.6e", r.total.lve) << "  FDD " << fmt("%.6e", r.total.fdd) << "  MVE "
    << fmt("%.6e", r.total.mve) << "\n";
  return o.str();
}

// ------------------------------------------------------------------ reconstruction

ReconResult evaluate_recon(const ReconOptions& o) {
  ReconResult r;
  std::string pdir = o.pred_dir;
  if (fs::is_directory(fs::path(pdir) / "npy")) pdir = (fs::path(pdir) / "npy").string();
  if (!fs::is_directory(pdir)) throw FormatError(o.pred_dir, "prediction folder does not exist");
  if (!fs::is_directory(o.gt_dir)) throw FormatError(o.gt_dir, "ground-truth folder does not exist");
  const bool filtered = !o.subjects.empty() || o.sentence_min > 0 || o.sentence_max < (1 << 30);
  struct Job {
    std::string stem, gt, pred;
  };
  std::vector<Job> jobs;
  std::vector<std::string> missing_gt;
  if (filtered) {
    std::vector<Stem> gts = list_npy(o.gt_dir, o.subjects, o.sentence_min, o.sentence_max);
    if (gts.empty()) throw FormatError(o.gt_dir, "no ground-truth .npy files match the subjects/sentences");
    require_subjects(gts, o.subjects, o.gt_dir);
    for (const auto& g : gts) {
      std::string p = (fs::path(pdir) / (g.stem + ".npy")).string();
      if (fs::exists(p))
        jobs.push_back({g.stem, g.path, p});
      else
        r.missing.push_back(p);
    }
  } else {
    for (const auto& p : list_npy(pdir, {}, 0, 1 << 30)) {
      std::string g = (fs::path(o.gt_dir) / (p.stem + ".npy")).string();
      if (fs::exists(g))
        jobs.push_back({p.stem, g, p.path});
      else
        missing_gt.push_back(g);
    }
    if (!missing_gt.empty())
      throw Error(std::to_string(missing_gt.size()) + " predictions in " + pdir + " have no ground truth:" +
                  join_missing(missing_gt));
  }
  if (!r.missing.empty() && !o.allow_missing)
    throw Error(std::to_string(r.missing.size()) + " ground-truth sequences have no reconstruction " +
                "(pass --allow-missing to evaluate the rest):" + join_missing(r.missing));
  if (jobs.empty()) throw Error("no reconstructions to evaluate in " + pdir);

  double l1 = 0, se = 0, l2 = 0;
  int64_t coords = 0, vcount = 0;
  int64_t done = 0;
  for (const Job& j : jobs) {
    if (o.progress) o.progress(done, static_cast<int64_t>(jobs.size()));
    Motion pred = load_motion(j.pred);
    if (r.sequences.empty()) {
      r.dataset = o.dataset == Dataset::Auto ? dataset_from_vertices(pred.vertices) : o.dataset;
      r.gt_stride = r.dataset == Dataset::Vocaset ? 2 : 1;
    }
    Motion gt = load_motion(j.gt, pred.vertices, r.gt_stride);
    ReconSequence s;
    s.stem = j.stem;
    s.pred_path = j.pred;
    s.gt_frames = gt.frames;
    s.pred_frames = pred.frames;
    s.frames = std::min(gt.frames, pred.frames);
    double a1 = 0, a2 = 0, a3 = 0;
    for (int64_t t = 0; t < s.frames; ++t) {
      const float* g = gt.frame(t);
      const float* p = pred.frame(t);
      for (int64_t v = 0; v < gt.vertices; ++v) {
        double d2 = 0;
        for (int k = 0; k < 3; ++k) {
          double d = double(p[3 * v + k]) - g[3 * v + k];
          a1 += std::fabs(d);
          d2 += d * d;
        }
        a2 += d2;
        a3 += std::sqrt(d2);
      }
    }
    const int64_t nc = s.frames * gt.vertices * 3, nv = s.frames * gt.vertices;
    s.l1 = a1 / static_cast<double>(nc);
    s.mse = a2 / static_cast<double>(nc);
    s.l2 = a3 / static_cast<double>(nv);
    l1 += a1;
    se += a2;
    l2 += a3;
    coords += nc;
    vcount += nv;
    r.frames += s.frames;
    r.sequences.push_back(s);
    ++done;
  }
  if (o.progress) o.progress(done, static_cast<int64_t>(jobs.size()));
  r.l1 = l1 / static_cast<double>(coords);
  r.mse = se / static_cast<double>(coords);
  r.l2 = l2 / static_cast<double>(vcount);
  return r;
}

std::string recon_result_json(const ReconResult& r) {
  nlohmann::json j = {{"l1", r.l1},
                      {"mse", r.mse},
                      {"l2", r.l2},
                      {"frames", r.frames},
                      {"sequences", static_cast<int64_t>(r.sequences.size())},
                      {"dataset", dataset_name(r.dataset)},
                      {"gt_stride", r.gt_stride},
                      {"missing", r.missing}};
  j["definitions"] = {
      {"l1", "mean over frames*V*3 coordinates of |pred - gt| (the stage-I training loss)"},
      {"mse", "mean over frames*V*3 coordinates of (pred - gt)^2"},
      {"l2", "mean over frames*V vertices of the Euclidean distance ||pred_v - gt_v||"},
      {"frames", "per sequence min(gt frames after the stride, prediction frames); totals are frame-weighted"}};
  nlohmann::json seq = nlohmann::json::array();
  for (const auto& s : r.sequences)
    seq.push_back({{"stem", s.stem}, {"prediction", s.pred_path}, {"gt_frames", s.gt_frames},
                   {"pred_frames", s.pred_frames}, {"frames", s.frames}, {"l1", s.l1}, {"mse", s.mse}, {"l2", s.l2}});
  j["per_sequence"] = seq;
  return j.dump(2) + "\n";
}

std::string format_recon_table(const ReconResult& r) {
  std::ostringstream o;
  o << "stage-I reconstruction, dataset " << dataset_name(r.dataset) << " (ground truth stride " << r.gt_stride
    << "): " << r.sequences.size() << " sequences, " << r.frames << " frames\n";
  int64_t cut = 0;
  for (const auto& s : r.sequences) cut += (s.gt_frames != s.pred_frames);
  if (cut) o << cut << " sequences differ in length; each was cut to the shorter one\n";
  if (!r.missing.empty()) o << "skipped " << r.missing.size() << " sequences without a reconstruction\n";
  o << "  L1  (mean |d| per coordinate)        " << fmt("%.6e", r.l1) << "\n"
    << "  MSE (mean d^2 per coordinate)        " << fmt("%.6e", r.mse) << "  = " << fmt("%.4f", r.mse * 1e5)
    << " x1e-5\n"
    << "  L2  (mean per-vertex distance)       " << fmt("%.6e", r.l2) << "\n";
  return o.str();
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
