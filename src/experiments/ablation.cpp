#include "codetalker/experiments/ablation.h"

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/data/dataset.h"
#include "codetalker/eval/codebook.h"
#include "codetalker/eval/metrics.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/config.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/vq_autoencoder.h"
#include "codetalker/progress.h"
#include "codetalker/train/common.h"
#include "codetalker/train/stage1.h"
#include "codetalker/train/stage2.h"
#include "ablation_tables.h"

namespace fs = std::filesystem;

namespace codetalker::experiments {

const char* table_name(AblationTable t) {
  switch (t) {
    case AblationTable::Table2: return "table2";
    case AblationTable::Table3: return "table3";
    case AblationTable::Codebook: return "codebook";
  }
  return "?";
}

std::vector<AblationTable> parse_tables(const std::string& s) {
  if (s == "2" || s == "table2") return {AblationTable::Table2};
  if (s == "3" || s == "table3") return {AblationTable::Table3};
  if (s == "codebook") return {AblationTable::Codebook};
  if (s == "all") return {AblationTable::Table2, AblationTable::Table3, AblationTable::Codebook};
  throw Error("--table: '" + s + "' is not one of 2, 3, codebook, all");
}

CodebookGrid parse_codebook_grid(const std::string& spec) {
  CodebookGrid g;
  std::string text = spec;
  std::replace(text.begin(), text.end(), ';', ' ');
  std::istringstream in(text);
  std::string axis;
  auto bad = [&](const std::string& why) -> Error {
    return Error("--grid '" + spec + "': " + why + " (expected e.g. \"P=0,1,2 H=4,8 N=16,64\")");
  };
  while (in >> axis) {
    g.star = false;
    const auto eq = axis.find('=');
    if (eq == std::string::npos || eq == 0) throw bad("'" + axis + "' is not AXIS=v1,v2,...");
    const std::string name = axis.substr(0, eq);
    std::vector<int64_t>* dst = name == "P" ? &g.P : name == "H" ? &g.H : name == "N" ? &g.N : nullptr;
    if (!dst) throw bad("unknown axis '" + name + "' (P = quant_factor, H = face_quan_num, N = n_embed)");
    if (!dst->empty()) throw bad("axis " + name + " given twice");
    std::istringstream vs(axis.substr(eq + 1));
    std::string v;
    while (std::getline(vs, v, ',')) {
      size_t used = 0;
      int64_t x = 0;
      try {
        x = std::stoll(v, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (v.empty() || used != v.size()) throw bad("'" + v + "' in axis " + name + " is not an integer");
      if (std::find(dst->begin(), dst->end(), x) == dst->end()) dst->push_back(x);
    }
    if (dst->empty()) throw bad("axis " + name + " has no values");
  }
  return g;
}

std::string detect_dataset(const std::string& data_root) {
  if (!fs::is_directory(data_root)) throw FormatError(data_root, "data root does not exist");
  for (const auto& [file, name] : std::vector<std::pair<const char*, const char*>>{
           {"synth_face.ply", "synth"}, {"BIWI.ply", "BIWI"}, {"FLAME_sample.ply", "vocaset"}})
    if (fs::exists(fs::path(data_root) / file)) return name;
  throw FormatError(data_root, "cannot tell the dataset (no synth_face.ply, BIWI.ply or FLAME_sample.ply): "
                               "pass --dataset vocaset|BIWI|synth");
}

namespace {

// ------------------------------------------------------------------ helpers

std::string abs_path(const std::string& p) { return fs::absolute(p).lexically_normal().string(); }

void set_string(io::Config& c, const std::string& key, const std::string& value) {
  c.set_value(key, io::ConfigValue::of_string(value), c.has(key) ? c.section_of(key) : "EXTRA");
}

std::string last_component(const std::string& key) {
  const auto dot = key.rfind('.');
  return dot == std::string::npos ? key : key.substr(dot + 1);
}

// --quick: the synthetic configs' network sizes and a few hundred steps per stage. On the
// default synth-data set at 400 stage-I / 300 stage-II steps the three cross-entropy rows
// still predicted one code per head (a still face, reported degenerate); at 600 / 600 every
// Table 3 row moved (issue 31; docs/ABLATIONS.md).
constexpr int64_t kQuickHidden = 64, kQuickSteps1 = 600, kQuickSteps2 = 600;

// ------------------------------------------------------------------ plans

// One variant before it runs: its configs and where its stages live.
struct Plan {
  std::string name, stage1_name;  // folders under OUT; stage1_name == name when the stage I is its own
  std::map<std::string, std::string> params;
  std::vector<std::pair<std::string, std::string>> model_keys;   // both stages
  std::vector<std::pair<std::string, std::string>> stage2_keys;  // stage II only
  std::string stage2_skip;  // non-empty: no stage II (why)
  io::Config cfg1, cfg2;
  std::string stage1_dir, stage2_dir;
  bool own_stage1() const { return stage1_name == name; }
};

struct Row {
  std::string plan, label;
};

struct Defaults {
  int64_t P = 0, H = 0, N = 0, C = 0, hidden = 0;
  bool vocaset_arch = true;  // face_quan_num * zquant_dim must equal hidden_size
};

class Runner {
 public:
  explicit Runner(const AblationOptions& o) : o_(o) {}

  AblationReport run();

 private:
  io::Config base_config(const std::string& path, int stage) const;
  void apply_common(io::Config& c, int stage) const;
  Plan& add_plan(const std::string& name, const std::string& stage1_name,
                 std::vector<std::pair<std::string, std::string>> model_keys,
                 std::vector<std::pair<std::string, std::string>> stage2_keys, std::map<std::string, std::string> params);
  std::vector<Row> table_rows(AblationTable t);
  void build_configs(Plan& p);
  void validate(const std::vector<AblationTable>& tables);
  void validate_data();
  StageOutcome& stage1(const std::string& plan);
  StageOutcome& stage2(const std::string& plan);
  StageOutcome run_stage(const io::Config& cfg, const std::string& dir, int stage, const std::string& label,
                         const std::function<std::map<std::string, double>(const std::string& ckpt)>& measure,
                         const std::string& stage1_dir = "");

  const AblationOptions& o_;
  Defaults d_;
  std::map<std::string, Plan> plans_;
  std::vector<std::string> order_;  // plan names in first-use order
  std::map<AblationTable, std::vector<Row>> rows_;
  std::map<std::string, StageOutcome> s1_, s2_;
  int64_t trained_ = 0;
  std::unique_ptr<Progress> progress_;
  int64_t stages_done_ = 0;
};

io::Config Runner::base_config(const std::string& path, int stage) const {
  io::Config c = io::Config::load(path);  // every path absolute (io/config.h)
  register_extra_keys(c);
  // --data-root moves every path inside the config's data root (the meshes, regions,
  // templates a config names beside its data), not data_root alone.
  const std::string old_root = c.get_string("data_root", "");
  if (!old_root.empty()) c.rebase_paths(old_root, abs_path(o_.data_root));
  set_string(c, "data_root", abs_path(o_.data_root));
  if (o_.dataset == "BIWI") {
    // The supplement reports BIWI-Test-A: the training subjects' sentences 37-40.
    set_string(c, "test_subjects", c.get_string("train_subjects"));
  }
  apply_common(c, stage);
  return c;
}

void Runner::apply_common(io::Config& c, int stage) const {
  if (o_.quick) {
    const int64_t H = c.get_int("face_quan_num");
    std::vector<std::pair<std::string, std::string>> q = {
        {"hidden_size", std::to_string(kQuickHidden)}, {"num_hidden_layers", "2"}, {"num_attention_heads", "4"},
        {"intermediate_size", std::to_string(2 * kQuickHidden)}, {"epochs", "100000"},
        {"max_steps", std::to_string(stage == 1 ? kQuickSteps1 : kQuickSteps2)}};
    const bool vocaset_arch = c.get_string("dataset", "vocaset") != "BIWI";
    if (vocaset_arch && H > 0 && kQuickHidden % H == 0) q.push_back({"zquant_dim", std::to_string(kQuickHidden / H)});
    if (stage == 2) q.insert(q.end(), {{"feature_dim", "64"}, {"num_layers", "2"}, {"n_head", "4"}});
    for (const auto& kv : q) c.set(kv.first, kv.second);
  }
  const int64_t epochs = stage == 1 ? o_.epochs_stage1 : o_.epochs_stage2;
  if (epochs > 0) c.set("epochs", std::to_string(epochs));
  if (o_.overrides.size() % 2) throw Error("ablate: overrides must be KEY VALUE pairs (odd count)");
  for (size_t i = 0; i + 1 < o_.overrides.size(); i += 2)
    if (c.has(last_component(o_.overrides[i]))) c.set(o_.overrides[i], o_.overrides[i + 1]);
}

Plan& Runner::add_plan(const std::string& name, const std::string& stage1_name,
                       std::vector<std::pair<std::string, std::string>> model_keys,
                       std::vector<std::pair<std::string, std::string>> stage2_keys,
                       std::map<std::string, std::string> params) {
  auto it = plans_.find(name);
  if (it != plans_.end()) return it->second;
  Plan p;
  p.name = name;
  p.stage1_name = stage1_name;
  p.model_keys = std::move(model_keys);
  p.stage2_keys = std::move(stage2_keys);
  p.params = std::move(params);
  order_.push_back(name);
  return plans_.emplace(name, std::move(p)).first->second;
}

std::vector<Row> Runner::table_rows(AblationTable t) {
  std::vector<Row> rows;
  const std::map<std::string, std::string> reg = {{"decoder", "regression"}};
  switch (t) {
    case AblationTable::Table2:
      add_plan("base", "base", {}, {}, {{"InstanceNorm", "yes"}});
      add_plan("no_in", "no_in", {{"instance_norm", "False"}}, {}, {{"InstanceNorm", "no"}});
      rows = {{"no_in", "w/o IN"}, {"base", "with IN (CodeTalker)"}};
      break;
    case AblationTable::Table3: {
      add_plan("base", "base", {}, {}, {});
      // The cross-entropy decoder (docs/CE_DECODER.md): PREDICTOR.decoder ce with LOSS.ce_weight,
      // LOSS.reg_weight, LOSS.motion_weight; the stage I is CodeTalker's.
      auto ce = [&](const std::string& name, const char* reg_w, const char* motion_w) {
        add_plan(name, "base", {},
                 {{"decoder", "ce"}, {"ce_weight", "1.0"}, {"reg_weight", reg_w}, {"motion_weight", motion_w}},
                 {{"decoder", "ce"}, {"ce_weight", "1.0"}, {"reg_weight", reg_w}, {"motion_weight", motion_w}});
      };
      ce("ce", "0.0", "0.0");
      ce("ce_reg", "1.0", "0.0");
      ce("ce_reg_motion", "1.0", "1.0");
      rows = {{"ce", "λ·CE"}, {"ce_reg", "λ·CE + L_reg"}, {"ce_reg_motion", "λ·CE + L_reg + L_motion"},
              {"base", "CodeTalker"}};
      break;
    }
    case AblationTable::Codebook: {
      CodebookGrid g = parse_codebook_grid(o_.grid);
      std::vector<std::array<int64_t, 3>> points;
      auto add = [&](int64_t p, int64_t h, int64_t n) {
        std::array<int64_t, 3> x = {p, h, n};
        if (std::find(points.begin(), points.end(), x) == points.end()) points.push_back(x);
      };
      if (g.star) {
        add(d_.P, d_.H, d_.N);
        for (int64_t p : {0, 1, 2}) add(p, d_.H, d_.N);
        if (d_.H >= 2) add(d_.P, d_.H / 2, d_.N);
        add(d_.P, d_.H * 2, d_.N);
        if (d_.N / 4 >= 2) add(d_.P, d_.H, d_.N / 4);
        add(d_.P, d_.H, d_.N * 4);
      } else {
        for (int64_t p : g.P.empty() ? std::vector<int64_t>{d_.P} : g.P)
          for (int64_t h : g.H.empty() ? std::vector<int64_t>{d_.H} : g.H)
            for (int64_t n : g.N.empty() ? std::vector<int64_t>{d_.N} : g.N) add(p, h, n);
      }
      for (const auto& x : points) {
        const int64_t p = x[0], h = x[1], n = x[2];
        if (h <= 0) throw Error("--grid: H (face_quan_num) must be positive, got " + std::to_string(h));
        if (n < 2) throw Error("--grid: N (n_embed) must be at least 2 (a codebook of " + std::to_string(n) +
                               " code(s) cannot code anything), got " + std::to_string(n));
        if (p < 0 || p > 8) throw Error("--grid: P (quant_factor) must be in 0..8, got " + std::to_string(p));
        int64_t c = d_.C;
        if (d_.vocaset_arch && h != d_.H) {
          // VOCASET's stage I has no post-projection: H * C must equal hidden_size.
          if (d_.hidden % h)
            throw Error("--grid: H = " + std::to_string(h) + " does not divide hidden_size " +
                        std::to_string(d_.hidden) + " (the VOCASET stage I codes hidden_size = H * C)");
          c = d_.hidden / h;
        }
        const bool is_default = p == d_.P && h == d_.H && n == d_.N;
        const std::string name = is_default ? "base"
                                            : "P" + std::to_string(p) + "_H" + std::to_string(h) + "_N" +
                                                  std::to_string(n);
        std::vector<std::pair<std::string, std::string>> keys;
        if (!is_default)
          keys = {{"quant_factor", std::to_string(p)}, {"face_quan_num", std::to_string(h)},
                  {"n_embed", std::to_string(n)}, {"zquant_dim", std::to_string(c)}};
        Plan& pl = add_plan(name, name, keys, {}, {});
        pl.params["P"] = std::to_string(p);
        pl.params["H"] = std::to_string(h);
        pl.params["N"] = std::to_string(n);
        pl.params["C"] = std::to_string(c);
        if (p > 0)
          pl.stage2_skip = "stage II predicts one row of H codes per frame; it needs quant_factor 0 (P = " +
                           std::to_string(p) + " codes 2^P frames per row)";
        rows.push_back({name, "P" + std::to_string(p) + " H" + std::to_string(h) + " N" + std::to_string(n) +
                                  (is_default ? " (config)" : "")});
      }
      break;
    }
  }
  return rows;
}

void Runner::build_configs(Plan& p) {
  const fs::path out = abs_path(o_.out);
  p.stage1_dir = (out / p.stage1_name / "stage1").string();
  p.stage2_dir = (out / p.name / "stage2").string();
  p.cfg1 = base_config(o_.stage1_config, 1);
  for (const auto& kv : p.model_keys) p.cfg1.set(kv.first, kv.second);
  set_string(p.cfg1, "save_path", p.stage1_dir);
  if (!p.stage2_skip.empty()) return;
  p.cfg2 = base_config(o_.stage2_config, 2);
  for (const auto& kv : p.model_keys) p.cfg2.set(kv.first, kv.second);
  for (const auto& kv : p.stage2_keys) p.cfg2.set(kv.first, kv.second);
  set_string(p.cfg2, "save_path", p.stage2_dir);
  set_string(p.cfg2, "vqvae_pretrained_path", (fs::path(p.stage1_dir) / "model" / "model.pth.tar").string());
}

// A run folder made with another config cannot be reused or resumed: name the first differing key.
// Only the length of the run (epochs, max_steps) may change.
// A folder whose run never saved anything holds nothing to reuse: its config is replaced.
void check_existing_config(const io::Config& cfg, const std::string& dir) {
  const fs::path file = fs::path(dir) / "config.yaml";
  if (!fs::exists(file) || !fs::exists(fs::path(dir) / "model" / "train_state.json")) return;
  io::Config old = io::Config::load(file.string());
  register_extra_keys(old);
  static const std::set<std::string> free_keys = {"epochs", "max_steps", "resume"};
  std::set<std::string> keys;
  for (const auto& k : cfg.keys()) keys.insert(k);
  for (const auto& k : old.keys()) keys.insert(k);
  for (const auto& k : keys) {
    if (free_keys.count(k)) continue;
    const bool a = cfg.has(k), b = old.has(k);
    if (a != b || (a && cfg.get(k) != old.get(k)))
      throw FormatError(file.string(), "this run folder was made with another config (key '" + k + "': " +
                                           (b ? old.get(k).repr() : "absent") + " there, " +
                                           (a ? cfg.get(k).repr() : "absent") +
                                           " now); remove the folder or use another --out");
  }
}

void Runner::validate_data() {
  if (o_.data_root.empty()) throw Error("ablate: --data-root is required");
  if (!fs::is_directory(o_.data_root)) throw FormatError(o_.data_root, "data root does not exist");
  // The data every variant reads is the same: check it once, with the longest window any variant needs.
  const Plan& first = plans_.at(order_.front());
  data::Dataset ds(dataset_spec_from(first.cfg1));
  for (data::Split s : {data::Split::Train, data::Split::Val, data::Split::Test})
    if (ds.samples(s).empty())
      throw FormatError(ds.spec().data_root,
                        std::string("no sequences in the ") + data::split_name(s) + " split of the config's subjects");
  int64_t window = 1;
  std::string window_plan;
  bool any_stage2 = false;
  for (const auto& name : order_) {
    const Plan& p = plans_.at(name);
    const int64_t w = int64_t(1) << p.cfg1.get_int("quant_factor", 0);
    if (w > window) window = w, window_plan = name;
    any_stage2 |= p.stage2_skip.empty();
    if (ds.vertex_dim() != p.cfg1.get_int("in_dim"))
      throw FormatError(p.cfg1.source(), "variant " + name + ": in_dim is " + std::to_string(p.cfg1.get_int("in_dim")) +
                                             " but the dataset templates have " + std::to_string(ds.vertex_dim()) +
                                             " values (V*3)");
  }
  if (window > 1) {
    const int64_t stride = ds.spec().is_vocaset() ? 2 : 1;
    for (data::Split s : {data::Split::Train, data::Split::Val, data::Split::Test})
      for (const auto& smp : ds.samples(s)) {
        const io::Array a = io::map_npy(smp.vertices_file);  // the shape only: no copy
        const int64_t frames = a.shape.empty() ? 0 : (a.shape[0] + stride - 1) / stride;
        if (frames < window)
          throw FormatError(smp.vertices_file,
                            std::to_string(frames) + " frames, shorter than the temporal window of " +
                                std::to_string(window) + " frames (2^quant_factor) of variant " + window_plan);
      }
  }
  if (any_stage2)
    for (const char* f : {"lve.txt", "fdd.txt"}) {
      const fs::path r = fs::path(o_.data_root) / "regions" / f;
      if (!fs::exists(r))
        throw FormatError(r.string(), "missing: LVE/FDD need the lip (lve.txt) and upper-face (fdd.txt) regions");
    }
}

void Runner::validate(const std::vector<AblationTable>& tables) {
  if (o_.out.empty()) throw Error("ablate: --out is required");
  if (o_.stage1_config.empty() || !fs::exists(o_.stage1_config))
    throw FormatError(o_.stage1_config, "stage-I config not found");
  if (o_.stage2_config.empty() || !fs::exists(o_.stage2_config))
    throw FormatError(o_.stage2_config, "stage-II config not found");
  if (o_.data_root.empty()) throw Error("ablate: --data-root is required");
  if (!fs::is_directory(o_.data_root)) throw FormatError(o_.data_root, "data root does not exist");
  // Overrides must name a key of at least one stage config.
  {
    io::Config c1 = io::Config::load(o_.stage1_config), c2 = io::Config::load(o_.stage2_config);
    register_extra_keys(c1);
    register_extra_keys(c2);
    static const std::set<std::string> owned = {"data_root", "save_path", "vqvae_pretrained_path", "model_path",
                                                "save_folder", "resume"};
    for (size_t i = 0; i + 1 < o_.overrides.size(); i += 2) {
      const std::string k = last_component(o_.overrides[i]);
      if (owned.count(k))
        throw Error("ablate: '" + k + "' is set by ablate for every run (use --data-root / --out)");
      if (!c1.has(k) && !c2.has(k))
        throw Error("ablate: override '" + o_.overrides[i] + "' is a key of neither " + o_.stage1_config + " nor " +
                    o_.stage2_config);
    }
  }
  const io::Config b = base_config(o_.stage1_config, 1);
  d_.P = b.get_int("quant_factor", 0);
  d_.H = b.get_int("face_quan_num");
  d_.N = b.get_int("n_embed");
  d_.C = b.get_int("zquant_dim");
  d_.hidden = b.get_int("hidden_size");
  d_.vocaset_arch = vq_config_from(b).variant == Variant::Vocaset;
  for (AblationTable t : tables) rows_[t] = table_rows(t);

  for (const auto& name : order_) {
    Plan& p = plans_.at(name);
    const std::string where = "variant " + name + ": ";
    try {
      build_configs(p);
      if (p.cfg1.get_int("n_embed") < 2)
        throw FormatError(p.cfg1.source(), "n_embed must be at least 2, got " + std::to_string(p.cfg1.get_int("n_embed")));
      torch::NoGradGuard ng;
      { VQAutoEncoder check(vq_config_from(p.cfg1)); }  // every stage-I consistency check
      Stage1Objective::from_config(p.cfg1, p.cfg1.get_int("in_dim"));  // its laplacian_mesh, if any
      if (p.stage2_skip.empty()) {
        if (p.cfg2.has("decoder")) {
          const std::string dec = p.cfg2.get_string("decoder");
          if (dec != "regression" && dec != "ce")
            throw FormatError(p.cfg2.source(), "unknown decoder '" + dec + "' (expected regression or ce)");
        }
        const std::string w2v = p.cfg2.get_string("wav2vec2model_path", "");
        if (w2v.empty() || !fs::is_directory(w2v))
          throw FormatError(p.cfg2.source(), "wav2vec2 folder not found: '" + w2v + "' (wav2vec2model_path)");
        CodeTalker check(codetalker_config_from(p.cfg2, w2v));  // every stage-II consistency check
      }
      if (p.own_stage1()) check_existing_config(p.cfg1, p.stage1_dir);
      if (p.stage2_skip.empty()) check_existing_config(p.cfg2, p.stage2_dir);
    } catch (const Error& e) {
      throw Error(where + e.what());
    }
  }
  validate_data();
}

// ------------------------------------------------------------------ running

struct RunState {
  bool has_checkpoint = false, done = false;
  int64_t epoch = 0, step = 0;
};

RunState run_state(const io::Config& cfg, const std::string& dir) {
  RunState s;
  const fs::path model = fs::path(dir) / "model";
  const fs::path ckpt = model / "model.pth.tar", meta = model / "train_state.json";
  if (!fs::exists(ckpt) || !fs::exists(meta)) return s;
  s.has_checkpoint = true;
  auto bytes = io::read_file(meta.string(), 1 << 20);
  try {
    auto j = nlohmann::json::parse(bytes.begin(), bytes.end());
    s.epoch = j.at("epoch").get<int64_t>();
    s.step = j.at("step").get<int64_t>();
  } catch (const std::exception& e) {
    throw FormatError(meta.string(), std::string("malformed training state: ") + e.what());
  }
  const int64_t max_steps = cfg.get_int("max_steps", 0);
  s.done = s.epoch >= cfg.get_int("epochs") || (max_steps > 0 && s.step >= max_steps);
  return s;
}

std::map<std::string, double> read_metrics(const std::string& path) {
  auto bytes = io::read_file(path, 1 << 20);
  std::map<std::string, double> m;
  try {
    auto j = nlohmann::json::parse(bytes.begin(), bytes.end());
    for (auto it = j.begin(); it != j.end(); ++it)
      if (it.value().is_number()) m[it.key()] = it.value().get<double>();
  } catch (const std::exception& e) {
    throw FormatError(path, std::string("malformed metrics: ") + e.what());
  }
  return m;
}

void write_metrics(const std::string& path, const std::map<std::string, double>& m) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& kv : m) j[kv.first] = kv.second;
  const std::string s = j.dump(2) + "\n";
  io::write_file_atomic(path, s.data(), s.size());
}

std::string read_small(const fs::path& p) {
  if (!fs::exists(p)) return {};
  auto b = io::read_file(p.string(), 1 << 20);
  return std::string(b.begin(), b.end());
}

StageOutcome Runner::run_stage(const io::Config& cfg, const std::string& dir, int stage, const std::string& label,
                               const std::function<std::map<std::string, double>(const std::string&)>& measure,
                               const std::string& stage1_dir) {
  StageOutcome out;
  try {
    fs::create_directories(dir);
    cfg.save((fs::path(dir) / "config.yaml").string());
    // A stage II is only valid for the stage I it was trained on: stage1_state.json records
    // that stage I's train_state.json; when the stage I has trained further since, start over.
    const fs::path stamp = fs::path(dir) / "stage1_state.json";
    const std::string s1_state = stage == 2 ? read_small(fs::path(stage1_dir) / "model" / "train_state.json") : "";
    if (stage == 2 && fs::exists(stamp) && read_small(stamp) != s1_state) {
      for (const char* f : {"model", "train_log.jsonl", "metrics.json", "result"}) fs::remove_all(fs::path(dir) / f);
      if (progress_ && progress_->enabled())
        std::fprintf(stderr, "\r\033[K[%s] its stage I changed: stage II starts over\n", label.c_str());
    }
    const RunState st = run_state(cfg, dir);
    const std::string ckpt = (fs::path(dir) / "model" / "model.pth.tar").string();
    if (progress_ && progress_->enabled())
      std::fprintf(stderr, "\r\033[K[%s] stage %s: %s\n", label.c_str(), stage == 1 ? "I" : "II",
                   st.done ? "finished run found, reusing it" : st.has_checkpoint ? "resuming" : "training");
    if (st.done) {
      out.state = "reused";
    } else {
      io::Config run = cfg;
      if (st.has_checkpoint) {
        set_string(run, "resume", ckpt);
        out.state = "resumed";
      } else {
        fs::remove(fs::path(dir) / "train_log.jsonl");  // a run that never saved starts over
        out.state = "trained";
      }
      if (stage == 2) io::write_file_atomic(stamp.string(), s1_state.data(), s1_state.size());
      if (stage == 1) train_stage1(run, {o_.quiet});
      else train_stage2(run, {o_.quiet});
      ++trained_;
    }
    const std::string mfile = (fs::path(dir) / "metrics.json").string();
    if (out.state == "reused" && fs::exists(mfile) && fs::last_write_time(mfile) >= fs::last_write_time(ckpt)) {
      out.metrics = read_metrics(mfile);
    } else {
      out.metrics = measure(ckpt);
      write_metrics(mfile, out.metrics);
    }
  } catch (const std::exception& e) {
    out.state = "failed";
    out.error = e.what();
    if (!o_.quiet) std::fprintf(stderr, "\r\033[K[%s] stage %s failed: %s\n", label.c_str(), stage == 1 ? "I" : "II", e.what());
  }
  if (progress_) progress_->update(++stages_done_, label);
  return out;
}

StageOutcome& Runner::stage1(const std::string& name) {
  const Plan& p = plans_.at(plans_.at(name).stage1_name);
  auto it = s1_.find(p.name);
  if (it != s1_.end()) return it->second;
  auto measure = [&](const std::string& ckpt) {
    io::Config t = p.cfg1;
    set_string(t, "model_path", ckpt);
    set_string(t, "save_folder", (fs::path(p.stage1_dir) / "result").string());
    const ReconstructionReport r = test_stage1(t, {true});
    eval::ReconOptions ro;  // how much the reconstructions move (as `eval --recon` reads them)
    ro.pred_dir = (fs::path(p.stage1_dir) / "result").string();
    const eval::ReconResult moves = eval::evaluate_recon(ro);
    std::map<std::string, double> m = {{"recon_l1", r.l1},
                                       {"recon_mse", r.mse},
                                       {"recon_vertex_l2", r.vertex_l2},
                                       {"test_sequences", double(r.sequences)},
                                       {"test_frames", double(r.frames)},
                                       {"gt_frame_change", moves.gt_change},
                                       {"pred_frame_change", moves.pred_change}};
    // Codebook usage over the training split (what the prior has learnt to use).
    const auto indices = collect_code_indices(t, ckpt, data::Split::Train, true);
    const auto u = eval::codebook_usage(indices, t.get_int("n_embed"));
    eval::write_codebook_usage((fs::path(p.stage1_dir) / "codebook_usage").string(), u,
                               "codebook usage, train split, " + p.name);
    m["perplexity"] = u.perplexity;
    m["codes_used"] = double(u.used);
    m["n_embed"] = double(u.n_embed);
    return m;
  };
  return s1_[p.name] = run_stage(p.cfg1, p.stage1_dir, 1, p.name, measure);
}

StageOutcome& Runner::stage2(const std::string& name) {
  auto it = s2_.find(name);
  if (it != s2_.end()) return it->second;
  const Plan& p = plans_.at(name);
  StageOutcome out;
  if (!p.stage2_skip.empty()) {
    out.state = "skipped";
    out.error = p.stage2_skip;
    return s2_[name] = out;
  }
  const StageOutcome& s1 = stage1(name);
  if (s1.state == "failed") {
    out.state = "failed";
    out.error = "its stage I (" + p.stage1_name + ") failed";
    if (progress_) progress_->update(++stages_done_, name);
    return s2_[name] = out;
  }
  auto measure = [&](const std::string& ckpt) {
    io::Config t = p.cfg2;
    const std::string pred = (fs::path(p.stage2_dir) / "result").string();
    set_string(t, "model_path", ckpt);
    set_string(t, "save_folder", pred);
    test_stage2(t, {true});
    // `eval` over what `test` wrote (its test.json: the dataset's ground-truth stride, the
    // conditions of unseen subjects; the frame-count rule of eval/metrics.h; docs/EVALUATION.md).
    eval::EvalOptions eo;
    eo.pred_dir = pred;
    const eval::Aggregate r = eval::evaluate(eo).total;
    return std::map<std::string, double>{{"lve", r.lve},
                                         {"fdd", r.fdd},
                                         {"mve", r.mve},
                                         {"test_predictions", double(r.sequences)},
                                         {"test_frames", double(r.frames)},
                                         {"gt_frame_change", r.gt_change},
                                         {"pred_frame_change", r.pred_change}};
  };
  return s2_[name] = run_stage(p.cfg2, p.stage2_dir, 2, name, measure, p.stage1_dir);
}

AblationReport Runner::run() {
  if (o_.tables.empty()) throw Error("ablate: no table to run (--table 2|3|codebook|all)");
  validate(o_.tables);  // throws before anything is trained or written
  fs::create_directories(o_.out);
  int64_t stages = 0;
  for (const auto& name : order_) {
    const Plan& p = plans_.at(name);
    stages += p.own_stage1() ? 1 : 0;
    stages += p.stage2_skip.empty() ? 1 : 0;
  }
  progress_ = std::make_unique<Progress>("ablate", stages, "stages", o_.quiet);
  AblationReport rep;
  std::set<std::string> failed, degenerate;
  for (AblationTable t : o_.tables) {
    TableResult tr;
    tr.table = t;
    for (const Row& row : rows_.at(t)) {
      const Plan& p = plans_.at(row.plan);
      VariantResult r;
      r.name = p.name;
      r.label = row.label;
      r.params = p.params;
      r.stage1_dir = p.stage1_dir;
      r.stage2_dir = p.stage2_skip.empty() ? p.stage2_dir : "";
      r.stage1 = stage1(p.name);
      r.stage2 = stage2(p.name);
      r.degenerate = still_note(r.stage1, "stage I");
      if (r.degenerate.empty()) r.degenerate = still_note(r.stage2, "stage II");
      if (r.failed()) failed.insert(r.name);
      if (!r.failed() && !r.degenerate.empty()) degenerate.insert(r.name);
      tr.rows.push_back(std::move(r));
    }
    // Table 3 shows CodeTalker's loss weights as each run used them (its stage-II config).
    tr.files = write_ablation_table(o_, t, tr.rows, [this](const std::string& variant, const char* key, double def) {
      return plans_.at(variant).cfg2.get_double(key, def);
    });
    rep.tables.push_back(std::move(tr));
  }
  progress_->finish();
  rep.stage_runs_trained = trained_;
  rep.failed_variants = static_cast<int64_t>(failed.size());
  rep.degenerate_variants = static_cast<int64_t>(degenerate.size());
  return rep;
}

}  // namespace

AblationReport run_ablation(const AblationOptions& opts) {
  Runner r(opts);
  return r.run();
}

}  // namespace codetalker::experiments
