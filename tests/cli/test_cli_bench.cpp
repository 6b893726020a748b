// `codetalker bench --whole-process` and `--save-random` (issue 21), on the small synth config:
// the rows name what they measured, the saved checkpoints are ones `predict` runs on.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <cstring>

#include <nlohmann/json.hpp>

#include "codetalker/infer/bench.h"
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

// The real-time simulation of `bench --stream`: a push starts when its chunk has arrived and
// the previous push is done; a frame's lag is when it is out minus its instant in the speech.
TEST(StreamBench, RealtimeLagQueuesPushesBehindSlowOnes) {
  // Three 0.1 s chunks at 10 fps, one frame each. Fast pushes: lag = arrival + compute - f/fps.
  auto fast = infer::realtime_lag({0.1, 0.2, 0.3}, {0.01, 0.01, 0.01}, {1, 1, 1}, 10.0);
  EXPECT_NEAR(fast.first, 0.11, 1e-12);
  EXPECT_NEAR(fast.last, 0.11, 1e-12);
  EXPECT_NEAR(fast.growth(), 0.0, 1e-12);
  // Pushes slower than the speech: each waits for the previous one, the lag grows by 0.1 s a push.
  auto slow = infer::realtime_lag({0.1, 0.2, 0.3}, {0.2, 0.2, 0.2}, {1, 1, 1}, 10.0);
  EXPECT_NEAR(slow.first, 0.3, 1e-12);   // done at 0.3
  EXPECT_NEAR(slow.last, 0.5, 1e-12);    // done at 0.7, frame instant 0.2
  EXPECT_NEAR(slow.growth(), 0.2, 1e-12);
  EXPECT_NEAR(slow.max, 0.5, 1e-12);
  // A push that emits no frame still takes its time; two frames from one push share its end.
  auto uneven = infer::realtime_lag({0.1, 0.2}, {0.05, 0.05}, {0, 2}, 10.0);
  EXPECT_NEAR(uneven.first, 0.25, 1e-12);
  EXPECT_NEAR(uneven.last, 0.15, 1e-12);
}

TEST(CliBench, StreamRowsOnTheSynthConfig) {
  std::string out;
  ASSERT_EQ(test::run_command(test::cli_path() + " -q bench --stream --configs " + test::source_dir() +
                                  "/config/synth/stage2.yaml --clips 2 --stream-encoder incremental,window",
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("\nsynth    cached incremental    2.0 "), std::string::npos) << out;
  EXPECT_NE(out.find("\nsynth    cached window         2.0 "), std::string::npos) << out;
  EXPECT_NE(out.find("growth"), std::string::npos) << out;
  EXPECT_NE(out.find("vs offline cached"), std::string::npos) << out;
  std::string bad;
  EXPECT_NE(test::run_command(test::cli_path() + " -q bench --stream --configs " + test::source_dir() +
                                  "/config/synth/stage2.yaml --clips 2 --stream-encoder nope",
                              &bad),
            0);
  EXPECT_NE(bad.find("unknown stream encoder 'nope'"), std::string::npos) << bad;
}
