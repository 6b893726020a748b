// `decoder ce` (Table 3's cross-entropy decoder) through the CLI on a tiny dataset:
// train (stage I, then stage II with the CE decoder), test, eval, predict (greedy and
// sampled), and the clear errors: unsupported engine modes, stream, a checkpoint of the
// other decoder, an unknown decoder.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/npy.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

std::string cli() { return ::codetalker::test::cli_path(); }

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += " " + (x.find(' ') != std::string::npos && x.front() != '\'' ? "'" + x + "'" : x);
  return s;
}

std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace

TEST(CliCEDecoder, TrainTestEvalPredictAndClearErrors) {
  const std::string root = test::make_tiny_dataset("cli-ce-data");
  const std::string out = test::temp_dir("cli-ce");
  const std::string v3 = std::to_string(test::kTinyVerts * 3);
  std::ofstream(root + "/regions_lve.txt") << "0, 1, 2, 3";
  std::ofstream(root + "/regions_fdd.txt") << "20, 21, 22";
  std::string log;

  // Stage I (a few epochs: a frozen prior).
  const std::string s1 = cli() + " -q train --config " + test::source_dir() + "/config/vocaset/stage1.yaml" +
                         join(test::tiny_overrides(root, out + "/s1")) + " in_dim " + v3 +
                         " base_lr 0.001 epochs 3";
  ASSERT_EQ(test::run_command(s1, &log), 0) << log;
  const std::string vq = out + "/s1/model/model.pth.tar";

  // An architecture-only wav2vec2 folder (trained from scratch in stage II).
  const std::string w2v = out + "/wav2vec2";
  fs::create_directories(w2v);
  std::ofstream(w2v + "/config.json") << R"({"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2,
      "intermediate_size": 32, "conv_dim": [16,16,16,16,16,16,16], "num_conv_pos_embedding_groups": 4,
      "layerdrop": 0.0, "mask_time_prob": 0.0})";
  const std::string cfg = test::source_dir() + "/config/vocaset/stage2.yaml";
  auto s2_overrides = [&](const std::string& save) {
    return join(test::tiny_overrides(root, save)) + " in_dim " + v3 + " vertice_dim " + v3 +
           " feature_dim 32 num_layers 1 dropout 0 base_lr 0.002 vqvae_pretrained_path " + vq +
           " wav2vec2model_path " + w2v;
  };
  const std::string ce = " decoder ce ce_weight 1 reg_weight 1 motion_weight 0";

  // An unknown decoder fails before anything is trained or written.
  ASSERT_EQ(test::run_command(cli() + " -q train --config " + cfg + s2_overrides(out + "/bad") + " decoder softmax", &log),
            1)
      << log;
  EXPECT_NE(log.find("stage2.yaml: unknown decoder 'softmax' (valid: regression, ce)"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out + "/bad/train_log.jsonl"));

  // Stage II with the CE decoder: the log reports CE and accuracy; the checkpoint has clear names.
  ASSERT_EQ(test::run_command(cli() + " -q train --config " + cfg + s2_overrides(out + "/s2") + ce + " epochs 4", &log), 0)
      << log;
  const std::string ckpt = out + "/s2/model/model.pth.tar";
  ASSERT_TRUE(fs::exists(ckpt));
  {
    std::ifstream f(out + "/s2/train_log.jsonl");
    std::string line;
    int steps = 0, vals = 0;
    while (std::getline(f, line)) {
      auto j = nlohmann::json::parse(line);
      if (j["kind"] == "step") {
        ++steps;
        for (const char* k : {"loss", "ce", "accuracy", "loss_reg", "loss_motion"}) EXPECT_TRUE(j.contains(k)) << line;
        EXPECT_NEAR(j["loss"].get<double>(), j["ce"].get<double>() + j["loss_reg"].get<double>(), 1e-6) << line;
      }
      if (j["kind"] == "val") {
        ++vals;
        EXPECT_TRUE(j.contains("ce")) << line;
        EXPECT_EQ(j["evaluations"].get<int>(), 2 * 3) << line;
      }
    }
    EXPECT_EQ(steps, 4 * 6);
    EXPECT_EQ(vals, 4);
  }

  // test: the test split for every training condition (greedy), as for the regression model.
  ASSERT_EQ(test::run_command(cli() + " -q test --config " + cfg + s2_overrides(out + "/s2") + ce + " model_path " +
                                  ckpt + " save_folder " + out + "/pred",
                              &log),
            0)
      << log;
  EXPECT_NE(log.find("wrote 6 predictions"), std::string::npos) << log;
  io::Array a = io::read_npy(out + "/pred/SubjTest_TA_sentence22_condition_SubjB_TA.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{35, test::kTinyVerts * 3}));

  // eval reads the predictions as for any model (ground truth cut to the 35 predicted frames:
  // 70 frames at 60 fps).
  fs::create_directories(root + "/gt35");
  for (const char* stem : {"SubjTest_TA_sentence21", "SubjTest_TA_sentence22"}) {
    io::Array g = io::read_npy(root + "/vertices_npy/" + stem + ".npy");
    std::vector<float> v = g.to_floats();
    v.resize(static_cast<size_t>(70 * g.shape[1]));
    io::write_npy(root + "/gt35/" + stem + ".npy", io::Array::from_floats(v, {70, g.shape[1]}));
  }
  ASSERT_EQ(test::run_command(cli() + " -q eval --pred " + out + "/pred --gt " + root + "/gt35 --templates " + root +
                                  "/templates.pkl --subjects " +
                                  "SubjTest_TA --condition SubjA_TA --dataset vocaset --lip-region " + root +
                                  "/regions_lve.txt --upper-region " + root + "/regions_fdd.txt",
                              &log),
            0)
      << log;
  EXPECT_NE(log.find("LVE"), std::string::npos) << log;

  // predict: greedy by default (= test's output), sampling is seeded.
  const std::string wav = root + "/wav/SubjTest_TA_sentence22.wav";
  const std::string pred = cli() + " -q predict --config " + cfg + " --checkpoint " + ckpt + " --wav " + wav +
                           " --templates " + root + "/templates.pkl --subject SubjTest_TA --condition SubjB_TA" +
                           s2_overrides(out + "/s2") + ce;
  ASSERT_EQ(test::run_command(pred + " --out " + out + "/greedy.npy", &log), 0) << log;
  EXPECT_EQ(slurp(out + "/greedy.npy"), slurp(out + "/pred/SubjTest_TA_sentence22_condition_SubjB_TA.npy"));
  ASSERT_EQ(test::run_command(pred + " --mode reference --out " + out + "/ref.npy", &log), 0) << log;
  EXPECT_EQ(slurp(out + "/greedy.npy"), slurp(out + "/ref.npy"));
  for (const char* f : {"/s1.npy", "/s2.npy"})
    ASSERT_EQ(test::run_command(pred + " --temperature 1.5 --top-p 0.95 --seed 4 --out " + out + f, &log), 0) << log;
  EXPECT_EQ(slurp(out + "/s1.npy"), slurp(out + "/s2.npy"));
  EXPECT_EQ(io::read_npy(out + "/s1.npy").shape, (std::vector<int64_t>{35, test::kTinyVerts * 3}));

  // Engine modes without a CE path: a clear error naming the mode, no output file.
  for (const char* mode : {"cached", "window"}) {
    const std::string o = out + "/" + mode + ".npy";
    EXPECT_EQ(test::run_command(pred + " --mode " + mode + " --out " + o, &log), 1) << log;
    EXPECT_NE(log.find(std::string("--mode ") + mode + " is not supported by decoder ce"), std::string::npos) << log;
    EXPECT_FALSE(fs::exists(o));
  }
  // stream: not for the CE decoder (its stage-I decode needs every code).
  EXPECT_EQ(test::run_command(cli() + " -q stream --config " + cfg + " --checkpoint " + ckpt + " --wav " + wav +
                                  " --templates " + root + "/templates.pkl --subject SubjTest_TA --condition SubjB_TA" +
                                  " --out " + out + "/stream.jsonl" + s2_overrides(out + "/s2") + ce,
                              &log),
            1)
      << log;
  EXPECT_NE(log.find("stream does not support decoder ce"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out + "/stream.jsonl"));
  // The CE checkpoint under a regression config: the first mismatching key and the decoder.
  EXPECT_EQ(test::run_command(pred + " decoder regression --out " + out + "/mismatch.npy", &log), 1) << log;
  EXPECT_NE(log.find("key '"), std::string::npos) << log;
  EXPECT_NE(log.find("the config selects decoder regression"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out + "/mismatch.npy"));
  // Sampling flags on a regression model are an error too.
  EXPECT_EQ(test::run_command(pred + " decoder regression --temperature 1 --out " + out + "/t.npy", &log), 1) << log;
  EXPECT_NE(log.find("only decoder ce"), std::string::npos) << log;
}
