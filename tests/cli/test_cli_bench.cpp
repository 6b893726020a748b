// `codetalker bench --whole-process` and `--save-random` (issue 21), on the small synth config:
// the rows name what they measured, the saved checkpoints are ones `predict` runs on.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <cstring>

#include <nlohmann/json.hpp>

#include "codetalker/io/config.h"
#include "codetalker/io/npy.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

TEST(CliBench, WholeProcessRowsAndSavedCheckpoints) {
  const std::string d = test::temp_dir("cli_bench_whole");
  const std::string cfg = test::source_dir() + "/config/synth/stage2.yaml";
  std::string out;
  const std::string cmd = test::cli_path() + " -q bench --whole-process --configs " + cfg + " --clips 1 --dir " + d +
                          "/wp --json " + d + "/w.json";
  ASSERT_EQ(test::run_command(cmd, &out), 0) << out;
  EXPECT_NE(out.find("synth"), std::string::npos) << out;
  std::ifstream jf(d + "/w.json");
  const auto j = nlohmann::json::parse(jf);
  ASSERT_EQ(j.at("whole_process").size(), 1u) << j.dump();
  const auto& row = j.at("whole_process")[0];
  const std::string stage1 = d + "/wp/synth-seed1_stage1.pth.tar", stage2 = d + "/wp/synth-seed1_stage2.pth.tar";
  ASSERT_TRUE(fs::exists(stage1) && fs::exists(stage2));
  EXPECT_EQ(row.at("checkpoint_bytes").get<uint64_t>(), fs::file_size(stage1) + fs::file_size(stage2));
  EXPECT_EQ(row.at("audio_s").get<double>(), 1.0);
  EXPECT_GT(row.at("wall_s").get<double>(), 0);
  EXPECT_GT(row.at("peak_rss_mb").get<double>(), 10);  // the child's, not ours
  // predict --timings was parsed: load + predict inside the whole process.
  EXPECT_GE(row.at("load_s").get<double>(), 0);
  EXPECT_GE(row.at("predict_s").get<double>(), 0);
  EXPECT_LE(row.at("load_s").get<double>() + row.at("predict_s").get<double>(), row.at("wall_s").get<double>());
  io::Array a = io::read_npy(d + "/wp/out-0.npy");
  ASSERT_EQ(a.shape.size(), 2u);
  EXPECT_GT(a.shape[0], 0);
  EXPECT_EQ(a.shape[1], 12108);  // the synth face's V*3

  // --save-random: the same files (reused), and a predict on them gives the bench's frames.
  ASSERT_EQ(test::run_command(test::cli_path() + " -q bench --save-random " + d + "/wp --configs " + cfg, &out), 0)
      << out;
  EXPECT_NE(out.find("--checkpoint " + stage2), std::string::npos) << out;
  const std::string subject = io::Config::load(cfg).get_string_list("train_subjects").at(0);
  EXPECT_NE(out.find("--condition " + subject), std::string::npos) << out;
  ASSERT_EQ(test::run_command(test::cli_path() + " -q predict --config " + cfg + " --checkpoint " + stage2 +
                                  " --vqvae " + stage1 + " --wav " + d + "/wp/clip-1s.wav --template " + d +
                                  "/wp/synth-seed1_template.npy --condition " + subject + " --out " + d +
                                  "/again.npy --timings",
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("timings: load "), std::string::npos) << out;
  io::Array b = io::read_npy(d + "/again.npy");
  ASSERT_EQ(a.shape, b.shape);
  EXPECT_EQ(std::memcmp(a.bytes(), b.bytes(), a.nbytes()), 0);
}
