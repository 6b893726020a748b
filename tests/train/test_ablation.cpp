// `codetalker ablate` end to end on a tiny generated dataset: Table 2 and the
// codebook sweep produce every row with finite numbers, finished runs are reused,
// interrupted ones resumed, a failing variant is reported while the others
// complete, and inconsistent input is refused before anything is trained.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/experiments/ablation.h"
#include "codetalker/io/config.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/train/stage1.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;
using namespace codetalker::experiments;

namespace {

std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

int64_t last_step(const std::string& run_dir) {
  std::ifstream f(run_dir + "/train_log.jsonl");
  std::string line, last;
  while (std::getline(f, line)) last = line;
  return last.empty() ? -1 : nlohmann::json::parse(last)["step"].get<int64_t>();
}

AblationOptions tiny_options(const std::string& root, const std::string& out, std::vector<AblationTable> tables,
                             int64_t steps = 3) {
  AblationOptions o;
  o.tables = std::move(tables);
  o.data_root = root;
  o.dataset = "vocaset";
  o.stage1_config = test::source_dir() + "/config/vocaset/stage1.yaml";
  o.stage2_config = test::source_dir() + "/config/vocaset/stage2.yaml";
  o.out = out;
  o.quiet = true;
  o.overrides = test::tiny_model_overrides(root);
  o.overrides.erase(o.overrides.begin(), o.overrides.begin() + 2);  // data_root: ablate sets it from --data-root
  if (o.overrides.size() < 2 || o.overrides[0] == "data_root") throw Error("tiny_model_overrides changed");
  const std::string w2v = test::write_tiny_wav2vec2_config(out + "-wav2vec2");
  o.overrides.insert(o.overrides.end(),
                     {"in_dim", std::to_string(test::kTinyVerts * 3), "vertice_dim", std::to_string(test::kTinyVerts * 3),
                      "feature_dim", "32", "num_layers", "1", "wav2vec2model_path", w2v, "epochs", "100", "max_steps",
                      std::to_string(steps), "base_lr", "0.001"});
  return o;
}

const TableResult& table(const AblationReport& r, AblationTable t) {
  for (const auto& x : r.tables)
    if (x.table == t) return x;
  throw Error("table missing from the report");
}

void expect_finite(const StageOutcome& s, const std::vector<std::string>& keys, const std::string& row) {
  for (const auto& k : keys) {
    auto it = s.metrics.find(k);
    ASSERT_NE(it, s.metrics.end()) << row << ": no " << k;
    EXPECT_TRUE(std::isfinite(it->second)) << row << ": " << k << " = " << it->second;
  }
}

size_t csv_rows(const std::string& path) {
  std::ifstream f(path);
  std::string line;
  size_t n = 0;
  while (std::getline(f, line)) ++n;
  return n - 1;  // header
}

TEST(Ablation, TableTwoAndCodebookProduceEveryRowAndFinishedRunsAreReused) {
  const std::string root = test::make_tiny_dataset("ablate-data-1");
  const std::string out = test::temp_dir("ablate-1") + "/out";
  AblationOptions o = tiny_options(root, out, {AblationTable::Table2, AblationTable::Codebook});
  const AblationReport r = run_ablation(o);
  EXPECT_EQ(r.failed_variants, 0);

  const TableResult& t2 = table(r, AblationTable::Table2);
  ASSERT_EQ(t2.rows.size(), 2u);
  EXPECT_EQ(t2.rows[0].name, "no_in");
  EXPECT_EQ(t2.rows[1].name, "base");
  for (const auto& row : t2.rows) {
    EXPECT_FALSE(row.failed()) << row.name << ": " << row.stage1.error << row.stage2.error;
    expect_finite(row.stage1, {"recon_l1", "recon_vertex_l2", "perplexity"}, row.name);
    expect_finite(row.stage2, {"lve", "fdd", "mve"}, row.name);
    EXPECT_GT(row.stage1.metrics.at("recon_l1"), 0);
    EXPECT_EQ(row.stage1.metrics.at("test_sequences"), 2);  // SubjTest_TA sentences 21, 22
    EXPECT_EQ(row.stage2.metrics.at("test_predictions"), 2 * 3);  // unseen: one per training subject
  }
  // The InstanceNorm switch reaches both stages' configs of the w/o-IN run.
  for (const char* stage : {"stage1", "stage2"}) {
    io::Config c = io::Config::load(out + "/no_in/" + stage + "/config.yaml");
    register_extra_keys(c);
    EXPECT_FALSE(c.get_bool("instance_norm")) << stage;
    EXPECT_EQ(c.get_string("save_path"), fs::absolute(out + "/no_in/" + stage).lexically_normal().string());
    EXPECT_TRUE(fs::exists(out + "/no_in/" + std::string(stage) + "/model/model.pth.tar"));
    EXPECT_TRUE(fs::exists(out + "/no_in/" + std::string(stage) + "/train_log.jsonl"));
  }
  EXPECT_TRUE(fs::exists(out + "/no_in/stage2/result/SubjTest_TA_sentence21_condition_SubjA_TA.npy"));
  EXPECT_TRUE(fs::exists(out + "/no_in/stage1/result/npy/SubjTest_TA_sentence21.npy"));
  EXPECT_TRUE(fs::exists(out + "/base/stage1/codebook_usage.png"));

  // Default grid: the config's point (shared with Table 2: "base"), P 1/2, H 2/8, N 4/64.
  const TableResult& cb = table(r, AblationTable::Codebook);
  std::vector<std::string> names;
  for (const auto& row : cb.rows) names.push_back(row.name);
  EXPECT_EQ(names, (std::vector<std::string>{"base", "P1_H4_N16", "P2_H4_N16", "P0_H2_N16", "P0_H8_N16", "P0_H4_N4",
                                             "P0_H4_N64"}));
  for (const auto& row : cb.rows) {
    EXPECT_FALSE(row.failed()) << row.name << ": " << row.stage1.error << row.stage2.error;
    expect_finite(row.stage1, {"recon_l1", "recon_vertex_l2", "perplexity", "codes_used"}, row.name);
    EXPECT_LE(row.stage1.metrics.at("codes_used"), std::stod(row.params.at("N")));
    if (row.params.at("P") == "0") {
      expect_finite(row.stage2, {"lve", "fdd"}, row.name);
    } else {
      EXPECT_EQ(row.stage2.state, "skipped") << row.name;
    }
  }
  {  // H = 8 with hidden_size 32: C = 4 (VOCASET-style stage I codes hidden_size = H * C)
    io::Config c = io::Config::load(out + "/P0_H8_N16/stage1/config.yaml");
    register_extra_keys(c);
    EXPECT_EQ(c.get_int("zquant_dim"), 4);
    EXPECT_EQ(c.get_int("face_quan_num"), 8);
  }
  // Stages trained: Table 2's four, then six more stage I and four stage II for the grid.
  EXPECT_EQ(r.stage_runs_trained, 4 + 6 + 4);

  for (const char* f : {"table2.md", "table2.csv", "codebook.md", "codebook.csv", "codebook.png", "codebook.svg",
                        "codebook_usage.png", "codebook_usage.svg"})
    EXPECT_TRUE(fs::exists(out + "/" + f)) << f;
  EXPECT_EQ(csv_rows(out + "/table2.csv"), 2u);
  EXPECT_EQ(csv_rows(out + "/codebook.csv"), 7u);
  const std::string md = read_text(out + "/table2.md");
  EXPECT_NE(md.find("LVE (×10⁻⁴ mm)"), std::string::npos) << md;
  EXPECT_NE(md.find("recon L1 (×10⁻⁵ mm)"), std::string::npos) << md;
  EXPECT_NE(md.find("published recon (×10⁻⁵ mm, VOCA-Test)"), std::string::npos) << md;
  EXPECT_NE(md.find("| w/o IN | no |"), std::string::npos) << md;
  EXPECT_EQ(md.find("nan"), std::string::npos) << md;
  for (auto& e : fs::recursive_directory_iterator(out))
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << "temporary left: " << e.path();

  // A second call retrains nothing: every stage is reused, checkpoints untouched.
  const auto ckpt = out + "/P0_H2_N16/stage1/model/model.pth.tar";
  const auto before = fs::last_write_time(ckpt);
  const AblationReport again = run_ablation(o);
  EXPECT_EQ(again.stage_runs_trained, 0);
  EXPECT_EQ(fs::last_write_time(ckpt), before);
  for (const auto& t : again.tables)
    for (const auto& row : t.rows) {
      EXPECT_EQ(row.stage1.state, "reused") << row.name;
      if (row.stage2.state != "skipped") {
        EXPECT_EQ(row.stage2.state, "reused") << row.name;
      }
    }
  EXPECT_EQ(read_text(out + "/table2.md"), md);
}

// Issue 31: config/synth's stage I names `laplacian_mesh: data/synth/synth_face.ply` (inside its
// data root, relative to the checkout): --data-root must move it with the data, and a row whose
// outputs do not move (learning rate 0: the zero-initialised output layer keeps the template,
// the zero-initialised feat_map one code) is reported degenerate, not "ok".
TEST(Ablation, DataRootMovesEveryDataPathAndStillRowsAreDegenerate) {
  const std::string root = test::make_tiny_dataset("ablate-data-synth");
  io::Mesh face;  // a strip of triangles over the tiny dataset's 30 vertices
  face.vertices.assign(test::kTinyVerts * 3, 0.f);
  for (int32_t i = 0; i + 2 < test::kTinyVerts; ++i) face.faces.insert(face.faces.end(), {i, i + 1, i + 2});
  io::write_ply(root + "/synth_face.ply", face);
  const std::string out = test::temp_dir("ablate-synth") + "/out";
  AblationOptions o = tiny_options(root, out, {AblationTable::Table2}, 1);
  o.dataset = "synth";
  o.stage1_config = test::source_dir() + "/config/synth/stage1.yaml";
  o.stage2_config = test::source_dir() + "/config/synth/stage2.yaml";
  o.overrides.insert(o.overrides.end(), {"base_lr", "0.0"});
  const AblationReport r = run_ablation(o);
  EXPECT_EQ(r.failed_variants, 0);
  const io::Config c = io::Config::load(out + "/base/stage1/config.yaml");
  EXPECT_EQ(c.get_string("laplacian_mesh"), fs::absolute(root + "/synth_face.ply").lexically_normal().string());
  EXPECT_GT(c.get_double("laplacian_weight"), 0);
  EXPECT_EQ(r.degenerate_variants, 2);
  for (const auto& row : table(r, AblationTable::Table2).rows) {
    EXPECT_FALSE(row.failed()) << row.name << ": " << row.stage1.error << row.stage2.error;
    EXPECT_NE(row.degenerate.find("the outputs do not move"), std::string::npos) << row.name << ": " << row.degenerate;
  }
  const std::string md = read_text(out + "/table2.md");
  EXPECT_EQ(md.find("| ok |"), std::string::npos) << md;
  EXPECT_NE(md.find("degenerate (stage I)"), std::string::npos) << md;
}

TEST(Ablation, AnInterruptedRunIsResumedAndAStageTwoFollowsItsStageOne) {
  const std::string root = test::make_tiny_dataset("ablate-data-5");
  const std::string out = test::temp_dir("ablate-5") + "/out";
  // Whole epochs (6 training sequences each) instead of max_steps.
  AblationOptions o = tiny_options(root, out, {AblationTable::Table2});
  o.overrides.resize(o.overrides.size() - 6);  // drop epochs, max_steps, base_lr
  ASSERT_EQ(o.overrides[o.overrides.size() - 2], "wav2vec2model_path");
  o.overrides.insert(o.overrides.end(), {"base_lr", "0.001"});
  o.epochs_stage1 = 1;
  o.epochs_stage2 = 1;
  run_ablation(o);
  EXPECT_EQ(last_step(out + "/base/stage2"), 6);
  // Stage II was stopped after one of two epochs: it resumes; stage I is finished: reused.
  o.epochs_stage2 = 2;
  AblationReport r = run_ablation(o);
  EXPECT_EQ(r.stage_runs_trained, 2);
  for (const auto& row : table(r, AblationTable::Table2).rows) {
    EXPECT_EQ(row.stage1.state, "reused") << row.name;
    EXPECT_EQ(row.stage2.state, "resumed") << row.name;
  }
  EXPECT_EQ(last_step(out + "/base/stage2"), 12);
  // Stage I trains one more epoch: its stage II no longer matches it and starts over.
  o.epochs_stage1 = 2;
  r = run_ablation(o);
  for (const auto& row : table(r, AblationTable::Table2).rows) {
    EXPECT_EQ(row.stage1.state, "resumed") << row.name;
    EXPECT_EQ(row.stage2.state, "trained") << row.name;
  }
  EXPECT_EQ(last_step(out + "/no_in/stage1"), 12);
  EXPECT_EQ(last_step(out + "/no_in/stage2"), 12);
}

TEST(Ablation, AFailingVariantIsReportedAndTheOthersComplete) {
  const std::string root = test::make_tiny_dataset("ablate-data-2");
  const std::string out = test::temp_dir("ablate-2") + "/out";
  // An interrupted w/o-IN run whose checkpoint is corrupt: resuming it fails.
  const std::string model = out + "/no_in/stage1/model";
  fs::create_directories(model);
  std::ofstream(model + "/model.pth.tar") << "not a checkpoint";
  std::ofstream(model + "/train_state.json") << R"({"epoch": 0, "step": 1})";  // not a record this version writes
  const AblationReport r = run_ablation(tiny_options(root, out, {AblationTable::Table2}));
  EXPECT_EQ(r.failed_variants, 1);
  const auto& rows = table(r, AblationTable::Table2).rows;
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].stage1.state, "failed");
  EXPECT_NE(rows[0].stage1.error.find("train_state.json"), std::string::npos) << rows[0].stage1.error;
  EXPECT_EQ(rows[0].stage2.state, "failed");
  EXPECT_NE(rows[0].stage2.error.find("stage I"), std::string::npos) << rows[0].stage2.error;
  EXPECT_FALSE(rows[1].failed()) << rows[1].stage1.error << rows[1].stage2.error;
  expect_finite(rows[1].stage2, {"lve", "fdd"}, "base");
  const std::string md = read_text(out + "/table2.md");
  EXPECT_NE(md.find("failed (stage I)"), std::string::npos) << md;
  EXPECT_NE(md.find("| ok |"), std::string::npos) << md;
}

// `f` throws an Error containing every `parts`, and `out` was not created.
template <class F>
void expect_refused(F f, const std::vector<std::string>& parts, const std::string& out) {
  try {
    f();
    ADD_FAILURE() << "no error; expected one mentioning " << parts.front();
  } catch (const Error& e) {
    for (const auto& p : parts) EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out)) << "written before the error: " << out;
}

TEST(Ablation, InconsistentInputIsRefusedBeforeAnythingIsTrained) {
  const std::string root = test::make_tiny_dataset("ablate-data-3");
  const std::string base = test::temp_dir("ablate-3");
  int k = 0;
  auto next = [&] { return base + "/out" + std::to_string(++k); };

  std::string out = next();
  AblationOptions o = tiny_options(root, out, {AblationTable::Codebook});
  o.data_root = root + "/missing";
  expect_refused([&] { run_ablation(o); }, {"missing", "does not exist"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Codebook});
  o.grid = "N=16,1";
  expect_refused([&] { run_ablation(o); }, {"n_embed", "at least 2"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Codebook});
  o.grid = "P=0,6";  // a window of 64 frames; the sequences have 36
  expect_refused([&] { run_ablation(o); }, {"vertices_npy/", "36 frames", "window of 64", "P6_H4_N16"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Codebook});
  o.grid = "H=5";  // does not divide hidden_size 32
  expect_refused([&] { run_ablation(o); }, {"H = 5", "hidden_size 32"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Table2});
  o.overrides.insert(o.overrides.end(), {"decoder", "transformer_xl"});
  expect_refused([&] { run_ablation(o); }, {"decoder"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Table2});
  o.overrides.insert(o.overrides.end(), {"no_such_key", "1"});
  expect_refused([&] { run_ablation(o); }, {"no_such_key"}, out);

  out = next();
  o = tiny_options(root, out, {AblationTable::Table2});
  o.overrides.insert(o.overrides.end(), {"feature_dim", "30"});  // not divisible by n_head 4
  expect_refused([&] { run_ablation(o); }, {"variant", "feature_dim"}, out);

  EXPECT_THROW(parse_tables("4"), Error);
  EXPECT_THROW(parse_codebook_grid("Q=1"), Error);
  EXPECT_THROW(parse_codebook_grid("P=a"), Error);
  EXPECT_THROW(parse_codebook_grid("P=1 P=2"), Error);
  const CodebookGrid g = parse_codebook_grid("P=0,1;N=8,8,32");
  EXPECT_FALSE(g.star);
  EXPECT_EQ(g.P, (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(g.N, (std::vector<int64_t>{8, 32}));
  EXPECT_TRUE(g.H.empty());
}

TEST(Ablation, ARunFolderMadeWithAnotherConfigIsRefused) {
  const std::string root = test::make_tiny_dataset("ablate-data-4");
  const std::string out = test::temp_dir("ablate-4") + "/out";
  AblationOptions o = tiny_options(root, out, {AblationTable::Codebook});
  o.grid = "N=8";
  run_ablation(o);
  const auto table_time = fs::last_write_time(out + "/codebook.md");
  o.overrides.insert(o.overrides.end(), {"intermediate_size", "64"});
  try {
    run_ablation(o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("P0_H4_N8/stage1/config.yaml"), std::string::npos) << m;
    EXPECT_NE(m.find("intermediate_size"), std::string::npos) << m;
  }
  EXPECT_EQ(fs::last_write_time(out + "/codebook.md"), table_time);
}

}  // namespace

// Table 3 in a tiny setting: CodeTalker and the three cross-entropy decoder variants on one shared
// stage I; every row finite, and the CE variants really learn (training CE well below log N).
TEST(Ablation, TableThreeTrainsTheCrossEntropyVariantsAndTheyLearn) {
  const std::string root = test::make_tiny_dataset("ablate-data-t3");
  const std::string out = test::temp_dir("ablate-t3") + "/out";
  const AblationReport r = run_ablation(tiny_options(root, out, {AblationTable::Table3}, 60));
  EXPECT_EQ(r.failed_variants, 0);
  const TableResult& t3 = table(r, AblationTable::Table3);
  std::vector<std::string> names;
  for (const auto& row : t3.rows) names.push_back(row.name);
  EXPECT_EQ(names, (std::vector<std::string>{"ce", "ce_reg", "ce_reg_motion", "base"}));
  const double log_n = std::log(16.0);  // n_embed 16
  for (const auto& row : t3.rows) {
    EXPECT_FALSE(row.failed()) << row.name << ": " << row.stage1.error << row.stage2.error;
    expect_finite(row.stage2, {"lve", "fdd", "mve"}, row.name);
    EXPECT_EQ(row.stage2.metrics.at("test_predictions"), 2 * 3);
    io::Config c = io::Config::load(out + "/" + row.name + "/stage2/config.yaml");
    register_extra_keys(c);
    EXPECT_EQ(c.get_string("decoder"), row.name == "base" ? "regression" : "ce") << row.name;
    if (row.name == "base") continue;
    // One stage I for every row: the CE variants use CodeTalker's.
    EXPECT_EQ(fs::path(c.get_string("vqvae_pretrained_path")).lexically_normal(),
              fs::absolute(out + "/base/stage1/model/model.pth.tar").lexically_normal())
        << row.name;
    EXPECT_FALSE(fs::exists(out + "/" + row.name + "/stage1/model/model.pth.tar")) << row.name;
    // The training log's cross-entropy: log N at the first step (zero-initialised logits), far below at the end.
    std::ifstream f(out + "/" + row.name + "/stage2/train_log.jsonl");
    std::string line;
    std::vector<double> ce;
    while (std::getline(f, line)) {
      const auto j = nlohmann::json::parse(line);
      if (j.value("kind", "") == "step" && j.contains("ce")) ce.push_back(j["ce"].get<double>());
    }
    ASSERT_GE(ce.size(), 50u) << row.name;
    EXPECT_NEAR(ce.front(), log_n, 0.1) << row.name;
    const double tail = *std::min_element(ce.end() - 5, ce.end());
    EXPECT_LT(tail, 0.6 * log_n) << row.name << ": CE " << ce.front() << " -> " << tail;
    std::cout << row.name << ": training CE " << ce.front() << " -> " << tail << " (log N " << log_n << "), LVE "
              << row.stage2.metrics.at("lve") << "\n";
  }
  const std::string md = read_text(out + "/table3.md");
  for (const char* label : {"λ·CE", "λ·CE + L_reg", "λ·CE + L_reg + L_motion", "CodeTalker"})
    EXPECT_NE(md.find(label), std::string::npos) << label << "\n" << md;
  EXPECT_EQ(csv_rows(out + "/table3.csv"), 4u);
}
