// `codetalker bench --whole-process` and `--save-random` (issue 21), on the small synth config:
// the rows name what they measured, the saved checkpoints are ones `predict` runs on.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <cmath>
#include <cstring>
#include <sstream>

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

// `bench --retarget --rig` with their defaults (the bundled head fitted onto itself ×100 and
// turned; a 10,000-point apply; a synthetic 52-target rig): each table has its rows, and the
// rows' numbers are what the measured work gives (a close fit, a small residual).
TEST(CliBench, RetargetAndRigTables) {
  std::string out;
  ASSERT_EQ(test::run_command("cd '" + test::source_dir() + "' && '" + test::cli_path() + "' -q bench --retarget --rig", &out),
            0)
      << out;
  auto row = [&](const std::string& start) -> std::vector<double> {
    const size_t at = out.find("\n" + start);
    if (at == std::string::npos) return {};
    std::istringstream line(out.substr(at + 1 + start.size(), out.find('\n', at + 1) - at - 1 - start.size()));
    std::vector<double> v;
    std::string word;
    while (line >> word) {
      try {
        v.push_back(std::stod(word));
      } catch (const std::exception&) {
        v.push_back(NAN);  // a word (the motion's name)
      }
    }
    return v;
  };
  const std::vector<double> fit = row("synth_face.ply x100 turned");
  ASSERT_EQ(fit.size(), 7u) << out;  // vertices, wall, cpu, align, register, face mean, face p95
  EXPECT_EQ(fit[0], 4036);
  EXPECT_GT(fit[1], 0);
  EXPECT_LT(fit[5], 1.5);  // the face residual, % of the diagonal
  const std::vector<double> apply = row("points on synth_face.ply");
  ASSERT_EQ(apply.size(), 4u) << out;  // vertices, frames, seconds, frames/s
  EXPECT_EQ(apply[0], 10000);
  EXPECT_EQ(apply[1], 5000);
  EXPECT_NEAR(apply[3], apply[1] / apply[2], 0.01 * apply[3] + 1);
  const std::vector<double> smooth = row("52 bumps on synth_face.ply");
  ASSERT_EQ(smooth.size(), 7u) << out;  // vertices, targets, motion, seconds, frames/s, steps, residual
  EXPECT_EQ(smooth[0], 4036);
  EXPECT_EQ(smooth[1], 52);
  EXPECT_GT(smooth[4], 0);
  EXPECT_LT(smooth[6], 2.0);  // residual % of the motion: weights in [0, 1] reproduce the frames
  EXPECT_NE(out.find("jumps/4"), std::string::npos) << out;
}
