#include "codetalker/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "codetalker/eval/format.h"
#include "codetalker/eval/manifest.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

// Evaluation of folders of predictions (eval, eval --recon): which files pair with which
// ground truth, at which stride, and the tables and JSON of the results.

namespace fs = std::filesystem;

namespace codetalker::eval {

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


bool in_filter(const std::string& stem, const std::set<std::string>& want, int lo, int hi) {
  if (!want.empty() && !want.count(subject_of(stem))) return false;
  const int sent = sentence_of(stem);
  return sent >= 0 ? (sent >= lo && sent <= hi) : (lo <= 0 && hi >= (1 << 30));
}

// The sequences a test record lists (filtered), each with its ground-truth file, which must exist.
std::vector<Stem> manifest_stems(const TestManifest& m, const std::string& gt_dir, const std::vector<std::string>& subjects,
                                 int lo, int hi, const std::string& manifest_path) {
  if (!fs::is_directory(gt_dir)) throw FormatError(gt_dir, "ground-truth folder does not exist (named by " + manifest_path + ")");
  const std::set<std::string> want(subjects.begin(), subjects.end());
  std::vector<Stem> out;
  std::vector<std::string> missing;
  for (const auto& q : m.sequences) {
    if (!in_filter(q.stem, want, lo, hi)) continue;
    const std::string p = (fs::path(gt_dir) / (q.stem + ".npy")).string();
    if (fs::exists(p)) out.push_back({q.stem, p});
    else missing.push_back(p);
  }
  if (!missing.empty())
    throw FormatError(gt_dir, std::to_string(missing.size()) + " sequences of " + manifest_path +
                                  " have no ground truth here:" + join_missing(missing));
  std::sort(out.begin(), out.end(), [](const Stem& a, const Stem& b) { return a.stem < b.stem; });
  return out;
}

// The dataset of the comparison (so the ground truth's stride): the test record's, the one
// asked for, or the one the vertex count identifies; never a guess.
Dataset dataset_of(Dataset asked, const std::optional<TestManifest>& m, const std::string& manifest_path,
                   int64_t verts, const std::string& gt_dir) {
  if (m) {
    if (asked != Dataset::Auto && asked != m->dataset)
      throw FormatError("--dataset", std::string("is ") + dataset_name(asked) + ", but " + manifest_path +
                                         " records that the predictions are of dataset " + dataset_name(m->dataset));
    return m->dataset;
  }
  if (asked != Dataset::Auto) return asked;
  const Dataset d = dataset_from_vertices(verts);
  if (d == Dataset::Auto)
    throw FormatError(gt_dir, "cannot tell the dataset of " + std::to_string(verts) +
                                  "-vertex ground truth (no test.json of `codetalker test` beside the predictions): "
                                  "pass --dataset vocaset (60 fps files of which every 2nd frame is compared, also "
                                  "synth-data's) or --dataset BIWI");
  return d;
}

int64_t stride_of(Dataset d, const std::optional<TestManifest>& m) {
  return m ? m->gt_stride : d == Dataset::Vocaset ? 2 : 1;
}

int64_t vertices_of(const std::string& npy) {
  const io::Array a = io::map_npy(npy);
  return a.ndim() == 3 ? a.shape[1] : (a.ndim() == 2 ? a.shape[1] / 3 : 0);
}

}  // namespace

EvalResult evaluate(const EvalOptions& o) {
  if (!fs::is_directory(o.pred_dir)) throw FormatError(o.pred_dir, "prediction folder does not exist");
  EvalResult r;
  const std::optional<TestManifest> m = find_test_manifest(o.pred_dir, &r.manifest);
  if (m && m->stage != 2)
    throw FormatError(r.manifest, "records a stage-I test (reconstructions): score it with eval --recon");
  const std::string gt_dir = !o.gt_dir.empty() ? o.gt_dir : m ? m->gt_dir : "";
  if (gt_dir.empty()) throw Error("eval: --gt is required (no test.json in " + o.pred_dir + " names the ground truth)");
  std::vector<Stem> gts = m ? manifest_stems(*m, gt_dir, o.subjects, o.sentence_min, o.sentence_max, r.manifest)
                            : list_npy(gt_dir, o.subjects, o.sentence_min, o.sentence_max);
  if (gts.empty()) throw FormatError(m ? r.manifest : gt_dir, "no ground-truth sequences match the subjects/sentences");
  require_subjects(gts, o.subjects, gt_dir);

  // Vertex count from the first ground truth; the dataset (and its stride) as dataset_of says.
  const int64_t verts = vertices_of(gts[0].path);
  r.dataset = dataset_of(o.dataset, m, r.manifest, verts, gt_dir);
  r.gt_stride = stride_of(r.dataset, m);
  std::map<std::string, std::vector<std::string>> recorded;  // stem -> conditions `test` wrote
  if (m)
    for (const auto& q : m->sequences) recorded[q.stem] = q.conditions;

  // Which prediction files to evaluate, before any heavy work.
  struct Job {
    const Stem* gt;
    std::string condition, pred;
  };
  std::vector<Job> jobs;
  auto file_for = [&](const Stem& g, const std::string& c) {
    return (fs::path(o.pred_dir) / (g.stem + "_condition_" + c + ".npy")).string();
  };
  auto found_conditions = [&](const Stem& g) {
    const std::string prefix = g.stem + "_condition_";
    std::vector<std::string> found;
    for (const auto& e : fs::directory_iterator(o.pred_dir)) {
      const std::string name = e.path().filename().string();
      if (name.size() > prefix.size() + 4 && name.compare(0, prefix.size(), prefix) == 0 &&
          e.path().extension() == ".npy")
        found.push_back(e.path().stem().string().substr(prefix.size()));
    }
    std::sort(found.begin(), found.end());
    return found;
  };
  for (const Stem& g : gts) {
    const std::string subject = subject_of(g.stem);
    std::vector<std::string> conds;
    bool must_exist = true;
    if (o.condition == "all" || (o.condition == "auto" && !m && !fs::exists(file_for(g, subject)))) {
      conds = found_conditions(g);
      if (conds.empty())
        r.missing.push_back(o.condition == "all" ? (fs::path(o.pred_dir) / (g.stem + "_condition_*.npy")).string()
                                                 : file_for(g, subject) + " (nor any " + g.stem + "_condition_*.npy)");
      must_exist = false;
    } else if (o.condition == "auto") {
      conds = m ? recorded.at(g.stem) : std::vector<std::string>{subject};
    } else {
      conds = {o.condition == "self" ? subject : o.condition};
    }
    for (const auto& c : conds) {
      const std::string p = file_for(g, c);
      if (!must_exist || fs::exists(p)) jobs.push_back({&g, c, p});
      else r.missing.push_back(p);
    }
  }
  if (!r.missing.empty() && !o.allow_missing)
    throw Error(std::to_string(r.missing.size()) + " of " + std::to_string(r.missing.size() + jobs.size()) +
                " predictions are missing (pass --allow-missing to evaluate the rest):" + join_missing(r.missing));
  if (jobs.empty()) throw Error("no predictions to evaluate in " + o.pred_dir);

  r.lip_region = o.lip_region.empty() ? default_region(gt_dir, "lve.txt", "--lip-region", "lip vertices (LVE)")
                                      : o.lip_region;
  r.upper_region = o.upper_region.empty()
                       ? default_region(gt_dir, "fdd.txt", "--upper-region", "upper-face vertices (FDD)")
                       : o.upper_region;
  std::vector<int64_t> lip = read_region(r.lip_region, o.one_based, verts);
  std::vector<int64_t> upper = read_region(r.upper_region, o.one_based, verts);
  r.lip_vertices = static_cast<int64_t>(lip.size());
  r.upper_vertices = static_cast<int64_t>(upper.size());
  std::string tsrc = !o.templates.empty() ? o.templates
                     : m                  ? m->templates
                                          : (data_root(gt_dir) / "templates.pkl").string();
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
    SequenceMetrics s = evaluate_sequence(gt, pred, template_for(templates, subject, tsrc), lip, upper, j.pred,
                                          o.allow_length_mismatch);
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
  return {{"lve", a.lve},       {"fdd", a.fdd},
          {"mve", a.mve},       {"frames", a.frames},
          {"sequences", a.sequences}, {"gt_frame_change", a.gt_change},
          {"pred_frame_change", a.pred_change}, {"motionless", a.motionless()}};
}

// The lines both tables print about lengths and motion.
std::string length_and_motion_notes(int64_t differ, int64_t beyond_one, double pred_change, double gt_change) {
  std::ostringstream o;
  if (differ)
    o << differ << " pairs differ in length" << (beyond_one ? "" : " by one frame") << "; each was compared over "
      << (beyond_one ? "the shorter length (--allow-length-mismatch)" : "the shorter one (the released rule)") << "\n";
  if (motionless(pred_change, gt_change))
    o << "DEGENERATE: the predictions do not move (mean frame-to-frame change " << format_number("%.3e", pred_change)
      << ", the ground truth's " << format_number("%.3e", gt_change) << "): these numbers describe a still face\n";
  return o.str();
}

double lve_scale(Dataset d) { return d == Dataset::BIWI ? 1e4 : 1e5; }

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
  j["test_record"] = r.manifest;
  j["missing"] = r.missing;
  nlohmann::json ps = nlohmann::json::object(), pc = nlohmann::json::object(), seq = nlohmann::json::array();
  for (const auto& kv : r.per_subject) ps[kv.first] = agg_json(kv.second);
  for (const auto& kv : r.per_condition) pc[kv.first] = agg_json(kv.second);
  for (const auto& s : r.sequences)
    seq.push_back({{"stem", s.stem}, {"subject", s.subject}, {"condition", s.condition}, {"prediction", s.pred_path},
                   {"frames", s.frames}, {"gt_frames", s.gt_frames}, {"pred_frames", s.pred_frames},
                   {"lve", s.lve}, {"fdd", s.fdd}, {"s_gt", s.s_gt}, {"s_pred", s.s_pred}, {"mve", s.mve},
                   {"gt_frame_change", s.gt_change}, {"pred_frame_change", s.pred_change}});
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
  if (!r.missing.empty()) o << "skipped " << r.missing.size() << " missing predictions\n";
  int64_t differ = 0, beyond = 0;
  for (const auto& s : r.sequences) {
    differ += s.gt_frames != s.pred_frames;
    beyond += std::abs(s.gt_frames - s.pred_frames) > 1;
  }
  o << length_and_motion_notes(differ, beyond, r.total.pred_change, r.total.gt_change);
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
  o << "raw: LVE " << format_number("%.6e", r.total.lve) << "  FDD " << format_number("%.6e", r.total.fdd) << "  MVE "
    << format_number("%.6e", r.total.mve) << "\n";
  return o.str();
}

// ------------------------------------------------------------------ reconstruction

ReconResult evaluate_recon(const ReconOptions& o) {
  ReconResult r;
  std::string pdir = o.pred_dir;
  if (fs::is_directory(fs::path(pdir) / "npy")) pdir = (fs::path(pdir) / "npy").string();
  if (!fs::is_directory(pdir)) throw FormatError(o.pred_dir, "prediction folder does not exist");
  const std::optional<TestManifest> m = find_test_manifest(pdir, &r.manifest);
  if (m && m->stage != 1)
    throw FormatError(r.manifest, "records a stage-II test (predictions): score it with eval, without --recon");
  const std::string gt_dir = !o.gt_dir.empty() ? o.gt_dir : m ? m->gt_dir : "";
  if (gt_dir.empty()) throw Error("eval --recon: --gt is required (no test.json in " + o.pred_dir + " names it)");
  if (!fs::is_directory(gt_dir)) throw FormatError(gt_dir, "ground-truth folder does not exist");
  const bool filtered = !o.subjects.empty() || o.sentence_min > 0 || o.sentence_max < (1 << 30);
  struct Job {
    std::string stem, gt, pred;
  };
  std::vector<Job> jobs;
  std::vector<std::string> missing_gt;
  if (m || filtered) {
    std::vector<Stem> gts = m ? manifest_stems(*m, gt_dir, o.subjects, o.sentence_min, o.sentence_max, r.manifest)
                              : list_npy(gt_dir, o.subjects, o.sentence_min, o.sentence_max);
    if (gts.empty()) throw FormatError(m ? r.manifest : gt_dir, "no ground-truth sequences match the subjects/sentences");
    require_subjects(gts, o.subjects, gt_dir);
    for (const auto& g : gts) {
      std::string p = (fs::path(pdir) / (g.stem + ".npy")).string();
      if (fs::exists(p))
        jobs.push_back({g.stem, g.path, p});
      else
        r.missing.push_back(p);
    }
  } else {
    for (const auto& p : list_npy(pdir, {}, 0, 1 << 30)) {
      std::string g = (fs::path(gt_dir) / (p.stem + ".npy")).string();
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
  r.dataset = dataset_of(o.dataset, m, r.manifest, vertices_of(jobs.front().gt), gt_dir);
  r.gt_stride = stride_of(r.dataset, m);

  double l1 = 0, se = 0, l2 = 0, gc = 0, pc = 0;
  int64_t coords = 0, vcount = 0;
  int64_t done = 0;
  for (const Job& j : jobs) {
    if (o.progress) o.progress(done, static_cast<int64_t>(jobs.size()));
    Motion pred = load_motion(j.pred);
    Motion gt = load_motion(j.gt, pred.vertices, r.gt_stride);
    ReconSequence s;
    s.stem = j.stem;
    s.pred_path = j.pred;
    s.gt_frames = gt.frames;
    s.pred_frames = pred.frames;
    s.frames = compared_frames(gt.frames, pred.frames, o.allow_length_mismatch, j.pred,
                               m ? m->frame_window - 1 : 1);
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
    gt.frames = pred.frames = s.frames;  // the frame change over the compared frames
    s.gt_change = mean_frame_change(gt);
    s.pred_change = mean_frame_change(pred);
    l1 += a1;
    se += a2;
    l2 += a3;
    gc += s.gt_change * static_cast<double>(s.frames);
    pc += s.pred_change * static_cast<double>(s.frames);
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
  r.gt_change = gc / static_cast<double>(r.frames);
  r.pred_change = pc / static_cast<double>(r.frames);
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
                      {"test_record", r.manifest},
                      {"gt_frame_change", r.gt_change},
                      {"pred_frame_change", r.pred_change},
                      {"motionless", motionless(r.pred_change, r.gt_change)},
                      {"missing", r.missing}};
  j["definitions"] = {
      {"l1", "mean over frames*V*3 coordinates of |pred - gt| (the stage-I training loss)"},
      {"mse", "mean over frames*V*3 coordinates of (pred - gt)^2"},
      {"l2", "mean over frames*V vertices of the Euclidean distance ||pred_v - gt_v||"},
      {"frames", "per sequence compared_frames(gt frames after the stride, prediction frames): the shorter when "
                 "they differ by one frame; totals are frame-weighted"}};
  nlohmann::json seq = nlohmann::json::array();
  for (const auto& s : r.sequences)
    seq.push_back({{"stem", s.stem}, {"prediction", s.pred_path}, {"gt_frames", s.gt_frames},
                   {"pred_frames", s.pred_frames}, {"frames", s.frames}, {"l1", s.l1}, {"mse", s.mse}, {"l2", s.l2},
                   {"gt_frame_change", s.gt_change}, {"pred_frame_change", s.pred_change}});
  j["per_sequence"] = seq;
  return j.dump(2) + "\n";
}

std::string format_recon_table(const ReconResult& r) {
  std::ostringstream o;
  o << "stage-I reconstruction, dataset " << dataset_name(r.dataset) << " (ground truth stride " << r.gt_stride
    << "): " << r.sequences.size() << " sequences, " << r.frames << " frames\n";
  int64_t differ = 0, beyond = 0;
  for (const auto& s : r.sequences) {
    differ += s.gt_frames != s.pred_frames;
    beyond += std::abs(s.gt_frames - s.pred_frames) > 1;
  }
  o << length_and_motion_notes(differ, beyond, r.pred_change, r.gt_change);
  if (!r.missing.empty()) o << "skipped " << r.missing.size() << " sequences without a reconstruction\n";
  o << "  L1  (mean |d| per coordinate)        " << format_number("%.6e", r.l1) << "\n"
    << "  MSE (mean d^2 per coordinate)        " << format_number("%.6e", r.mse) << "  = " << format_number("%.4f", r.mse * 1e5)
    << " x1e-5\n"
    << "  L2  (mean per-vertex distance)       " << format_number("%.6e", r.l2) << "\n";
  return o.str();
}

}  // namespace codetalker::eval
