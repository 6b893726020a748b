// Training, resuming and testing both stages end to end on a small dataset
// generated here in the VOCASET layout.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/audio.h"
#include "codetalker/io/checkpoint.h"
#include "codetalker/io/config.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage1.h"
#include "codetalker/train/stage2.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

constexpr int64_t kVerts = test::kTinyVerts;
const std::vector<std::string>& kTrain = test::tiny_train_subjects();
std::string make_dataset(const std::string& name) { return test::make_tiny_dataset(name); }
std::vector<std::string> common_overrides(const std::string& root, const std::string& out) {
  return test::tiny_overrides(root, out);
}

io::Config stage1_config(const std::string& root, const std::string& out, std::vector<std::string> extra) {
  io::Config cfg = io::Config::load(test::source_dir() + "/config/vocaset/stage1.yaml");
  register_extra_keys(cfg);
  auto o = common_overrides(root, out);
  o.insert(o.end(), {"in_dim", std::to_string(kVerts * 3), "base_lr", "0.001"});
  o.insert(o.end(), extra.begin(), extra.end());
  cfg.merge_overrides(o);
  return cfg;
}

std::vector<nlohmann::json> read_log(const std::string& dir) {
  std::vector<nlohmann::json> out;
  std::ifstream f(dir + "/train_log.jsonl");
  std::string line;
  while (std::getline(f, line)) out.push_back(nlohmann::json::parse(line));
  return out;
}

double mean_loss(const std::vector<nlohmann::json>& log, const char* kind, size_t from, size_t to) {
  double sum = 0;
  int n = 0;
  for (size_t i = 0; i < log.size(); ++i)
    if (log[i]["kind"] == kind && log[i]["step"].get<size_t>() > from && log[i]["step"].get<size_t>() <= to) {
      sum += log[i]["loss"].get<double>();
      ++n;
    }
  return n ? sum / n : NAN;
}

TEST(Training, StageOneLearnsResumesAndTests) {
  const std::string root = make_dataset("train-data-1");
  const std::string out = test::temp_dir("train-s1");
  io::Config cfg = stage1_config(root, out, {"epochs", "12", "dropout", "0"});
  train_stage1(cfg, {true});
  auto log = read_log(out);
  const double early = mean_loss(log, "step", 0, 6), late = mean_loss(log, "step", 66, 72);
  EXPECT_LT(late, 0.7 * early) << "loss did not go down: " << early << " -> " << late;
  const std::string ckpt = out + "/model/model.pth.tar";
  ASSERT_TRUE(fs::exists(ckpt));
  // Official layout: {'state_dict': ...} that loads strictly into a fresh model.
  auto sd = io::read_checkpoint(ckpt, {"state_dict", false});
  EXPECT_EQ(sd.front().first, "encoder.vertice_mapping.0.weight");
  VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg), ckpt);
  if (test::have_python_torch()) {
    std::string py;
    ASSERT_EQ(test::run_command("/usr/bin/python3 -c \"import torch; c=torch.load('" + ckpt +
                                    "'); print(len(c['state_dict']), tuple(c['state_dict']['quantize.embedding.weight'].shape))\"",
                                &py),
              0)
        << py;
    EXPECT_NE(py.find("(16, 8)"), std::string::npos) << py;
  }

  // Resume two more epochs: the run continues at epoch 13 with the saved optimizer state.
  io::Config more = stage1_config(root, out, {"epochs", "14", "dropout", "0", "resume", ckpt});
  train_stage1(more, {true});
  auto log2 = read_log(out);
  EXPECT_EQ(log2.back()["epoch"].get<int>(), 14);
  EXPECT_GT(log2.back()["step"].get<int>(), log.back()["step"].get<int>());

  io::Config tcfg = stage1_config(root, out, {"model_path", ckpt, "save_folder", out + "/test"});
  ReconstructionReport r = test_stage1(tcfg, {true});
  EXPECT_EQ(r.sequences, 2);
  EXPECT_EQ(r.frames, 72);
  EXPECT_TRUE(fs::exists(out + "/test/npy/SubjTest_TA_sentence21.npy"));
  EXPECT_GT(r.l1, 0);
}

// zero_init_output (models/README.md): the decoder's output layer starts at zero, and a
// coordinate whose displacement is 0 in every training frame (the tiny dataset's first one:
// its offsets are 0 x the mouth curve) keeps exactly zero weights and bias (L1 gradient
// sign(0) = 0) while the moving ones learn; without the option its row keeps its random start.
TEST(Training, ZeroInitialisedOutputKeepsStillCoordinatesExactlyStill) {
  const std::string root = make_dataset("train-data-zero");
  auto output_rows = [&](bool zero, const std::string& name) {
    const std::string out = test::temp_dir(name);
    io::Config cfg = stage1_config(root, out, {"epochs", "3", "dropout", "0"});
    cfg.set_value("zero_init_output", io::ConfigValue::of_bool(zero), "TRAIN");
    train_stage1(cfg, {true});
    VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg), out + "/model/model.pth.tar");
    const auto& lin = m->decoder->output();
    return std::make_pair(lin->weight.detach().clone(), lin->bias.detach().clone());
  };
  auto [w, b] = output_rows(true, "train-s1-zero");
  ASSERT_EQ(w.size(0), kVerts * 3);
  EXPECT_EQ(w[0].abs().max().item<float>(), 0.0f);
  EXPECT_EQ(b[0].item<float>(), 0.0f);
  EXPECT_GT(w[kVerts * 3 - 1].abs().max().item<float>(), 0.0f);  // the largest motion learnt something
  auto [w0, b0] = output_rows(false, "train-s1-random");
  EXPECT_GT(w0[0].abs().max().item<float>(), 0.0f);
}

TEST(Training, MaxStepsStopsAndACheckpointIsAlwaysComplete) {
  const std::string root = make_dataset("train-data-2");
  const std::string out = test::temp_dir("train-s1-steps");
  train_stage1(stage1_config(root, out, {"epochs", "100", "max_steps", "5"}), {true});
  auto log = read_log(out);
  EXPECT_EQ(log.back()["step"].get<int>(), 5);
  for (auto& e : fs::directory_iterator(out + "/model"))
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << "temporary left: " << e.path();
}

// Issue 31: a run stopped by max_steps inside an epoch and resumed continues that epoch's
// sample order (train_state.json's epoch_position), so it ends with the weights of the
// uninterrupted run, bit for bit (same process, same threads), and logs each epoch once.
// Before, the resumed run started the next epoch and skipped the rest of the stopped one.
TEST(Training, ResumedFromAMaxStepsStopEqualsTheUninterruptedRun) {
  const std::string root = make_dataset("train-data-resume");
  const std::string ref = test::temp_dir("train-s1-ref"), run = test::temp_dir("train-s1-stopped");
  // 6 training sequences an epoch: stop at step 4 (inside epoch 1), resume to 10 (inside epoch 2).
  train_stage1(stage1_config(root, ref, {"epochs", "100", "max_steps", "10"}), {true});
  train_stage1(stage1_config(root, run, {"epochs", "100", "max_steps", "4"}), {true});
  const std::string ckpt = run + "/model/model.pth.tar";
  train_stage1(stage1_config(root, run, {"epochs", "100", "max_steps", "10", "resume", ckpt}), {true});
  const auto a = read_state_dict_file(ref + "/model/model.pth.tar"), b = read_state_dict_file(ckpt);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(torch::equal(to_tensor(a[i].second), to_tensor(b[i].second))) << a[i].first << " differs";
  }
  auto epochs = [](const std::vector<nlohmann::json>& log) {
    std::vector<nlohmann::json> e;
    for (const auto& j : log)
      if (j["kind"] == "epoch") e.push_back(j);
    return e;
  };
  const auto ea = epochs(read_log(ref)), eb = epochs(read_log(run));
  ASSERT_EQ(ea.size(), 1u);  // epoch 1 complete; epoch 2 stopped inside
  ASSERT_EQ(eb.size(), 1u);
  EXPECT_EQ(eb[0]["epoch"], 1);
  EXPECT_EQ(eb[0]["step"], 6);
  EXPECT_NEAR(eb[0]["loss"].get<double>(), ea[0]["loss"].get<double>(), 1e-9 * std::fabs(ea[0]["loss"].get<double>()));
  auto state = [](const std::string& d) {
    std::ifstream f(d + "/model/train_state.json");
    return nlohmann::json::parse(f);
  };
  EXPECT_EQ(state(run)["epoch"], 1);  // epochs completed
  EXPECT_EQ(state(run)["epoch_position"], 4);
  EXPECT_EQ(state(run)["step"], 10);
}

TEST(Training, StageTwoTrainsFromAHuggingFaceFolderAndPredictsTheTestSplit) {
  const std::string root = make_dataset("train-data-3");
  const std::string out = test::temp_dir("train-s2");
  // Stage I first (a few steps are enough for a frozen prior).
  train_stage1(stage1_config(root, out + "/s1", {"epochs", "2"}), {true});
  // A tiny wav2vec2 folder as Hugging Face writes it: config.json + pytorch_model.bin.
  const std::string w2v = test::write_tiny_wav2vec2_config(out + "/wav2vec2");
  Wav2Vec2Model w(Wav2Vec2Config::from_json_file(w2v + "/config.json"));
  io::write_checkpoint(w2v + "/pytorch_model.bin", state_dict(*w), "");

  io::Config cfg = io::Config::load(test::source_dir() + "/config/vocaset/stage2.yaml");
  register_extra_keys(cfg);
  auto o = common_overrides(root, out + "/s2");
  o.insert(o.end(), {"in_dim", std::to_string(kVerts * 3), "vertice_dim", std::to_string(kVerts * 3), "feature_dim",
                     "32", "num_layers", "1", "epochs", "2", "vqvae_pretrained_path", out + "/s1/model/model.pth.tar",
                     "wav2vec2model_path", w2v});
  cfg.merge_overrides(o);
  train_stage2(cfg, {true});
  const std::string ckpt = out + "/s2/model/model.pth.tar";
  auto sd = io::read_checkpoint(ckpt);
  EXPECT_FALSE(sd.empty());
  for (auto& kv : sd) EXPECT_NE(kv.first.rfind("autoencoder.", 0), 0u) << "saved " << kv.first;
  auto log = read_log(out + "/s2");
  bool val = false;
  for (auto& e : log) val |= e["kind"] == "val" && e["evaluations"].get<int>() == 2 * 3;  // unseen: every condition
  EXPECT_TRUE(val);

  // Resume one more epoch (the checkpoint has no autoencoder.* keys).
  io::Config more = cfg;
  more.merge_overrides({"epochs", "3", "resume", ckpt});
  train_stage2(more, {true});
  EXPECT_EQ(read_log(out + "/s2").back()["epoch"].get<int>(), 3);

  cfg.merge_overrides({"model_path", ckpt, "save_folder", out + "/pred"});
  EXPECT_EQ(test_stage2(cfg, {true}), 2 * 3);
  for (const auto& c : kTrain) {
    const std::string f = out + "/pred/SubjTest_TA_sentence22_condition_" + c + ".npy";
    ASSERT_TRUE(fs::exists(f)) << f;
    io::Array a = io::read_npy(f);
    // predict takes its length from the audio: 19200 samples -> 59 frames at 50 Hz -> int(59/50*30) = 35.
    EXPECT_EQ(a.shape, (std::vector<int64_t>{35, kVerts * 3}));
  }
}

}  // namespace
