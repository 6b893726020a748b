// End-to-end checks of `codetalker eval`, `codetalker lipdist` and `ablate` from another folder.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/array.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

namespace {

std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// T frames of V vertices; vertex 1 moves by `off` in z.
void save_seq(const std::string& path, int T, int V, float off) {
  std::vector<float> v(static_cast<size_t>(T * V * 3), 0.f);
  for (int t = 0; t < T; ++t) v[static_cast<size_t>((t * V + 1) * 3 + 2)] = off;
  io::write_npy(path, io::Array::from_floats(v, {T, V * 3}));
}

std::string cli() { return ::codetalker::test::cli_path(); }

}  // namespace

TEST(CliEval, TableJsonAndMissingPredictions) {
  std::string d = test::temp_dir("cli_eval");
  const int V = 4;
  fs::create_directories(d + "/vertices_npy");
  fs::create_directories(d + "/pred");
  fs::create_directories(d + "/regions");
  std::ofstream(d + "/regions/lve.txt") << "1, 2";
  std::ofstream(d + "/regions/fdd.txt") << "0,3";
  io::pickle::save_array_dict(d + "/templates.pkl",
                              {{"F2", io::Array::from_doubles(std::vector<double>(V * 3, 0.0), {V, 3})}});
  save_seq(d + "/vertices_npy/F2_e37.npy", 3, V, 0.f);
  save_seq(d + "/vertices_npy/F2_e38.npy", 3, V, 0.f);
  save_seq(d + "/pred/F2_e37_condition_F2.npy", 4, V, 0.01f);
  std::string out;
  std::string cmd = cli() + " eval --pred " + d + "/pred --gt " + d + "/vertices_npy --sentences 37-40 --dataset BIWI --json " +
                    d + "/m.json";
  EXPECT_EQ(test::run_command(cmd, &out), 1) << out;
  EXPECT_NE(out.find("F2_e38_condition_F2.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("--allow-missing"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(d + "/m.json"));  // no partial output
  EXPECT_EQ(test::run_command(cmd + " --allow-missing", &out), 0) << out;
  std::string json = slurp(d + "/m.json");
  size_t at = json.find("\n  \"lve\": ");  // top-level value (raw, unscaled)
  ASSERT_NE(at, std::string::npos) << json;
  EXPECT_NEAR(std::stod(json.substr(at + 10)), 1e-4, 1e-10) << json;  // 0.01f^2
  EXPECT_NE(json.find("\"frames\": 3"), std::string::npos) << json;
  EXPECT_NE(out.find("LVE"), std::string::npos) << out;
  // NaN in a prediction: a clear error naming the file.
  std::vector<float> bad(3 * V * 3, 0.f);
  bad[5] = NAN;
  io::write_npy(d + "/pred/F2_e38_condition_F2.npy", io::Array::from_floats(bad, {3, V * 3}));
  EXPECT_EQ(test::run_command(cmd, &out), 1) << out;
  EXPECT_NE(out.find("F2_e38_condition_F2.npy: NaN at frame 0, vertex 1"), std::string::npos) << out;
}

TEST(CliLipdist, WritesPngSvgCsv) {
  std::string d = test::temp_dir("cli_lipdist");
  const int V = 3;
  std::vector<float> a(2 * V * 3, 0.f), b(3 * V * 3, 0.f);
  a[3 * 1 + 1] = 1.f;              // frame 0: vertex 1 at y=1 -> distance 1 to vertex 2
  a[V * 3 + 3 * 1 + 1] = 2.f;      // frame 1: 2
  for (int t = 0; t < 3; ++t) b[static_cast<size_t>(t * V * 3 + 3 * 1)] = 0.5f;
  io::write_npy(d + "/gt.npy", io::Array::from_floats(a, {2, V * 3}));
  io::write_npy(d + "/p.npy", io::Array::from_floats(b, {3, V, 3}));
  std::string out;
  EXPECT_EQ(test::run_command(cli() + " lipdist --seq " + d + "/gt.npy:GT --seq " + d +
                                  "/p.npy:ours --upper-lip 1 --lower-lip 2 --fps 25 --out " + d + "/fig.png",
                              &out),
            0)
      << out;
  EXPECT_EQ(slurp(d + "/fig.csv"), "frame,time_s,GT,ours\n0,0.000000,1,0.5\n1,0.040000,2,0.5\n2,0.080000,,0.5\n");
  EXPECT_EQ(slurp(d + "/fig.png").substr(1, 3), "PNG");
  EXPECT_NE(slurp(d + "/fig.svg").find("<svg"), std::string::npos);
  // Unknown topology without vertices: a clear error.
  EXPECT_EQ(test::run_command(cli() + " lipdist --seq " + d + "/gt.npy --out " + d + "/x.png", &out), 1) << out;
  EXPECT_NE(out.find("--upper-lip"), std::string::npos) << out;
}

// `--stride` decimates the ground truth (the first --seq) only: the predictions are at the
// dataset's frame rate already (before, every sequence was decimated: predictions came out at
// half their rate on the ground truth's time axis). A sequence at another rate is an error.
TEST(CliLipdist, StrideAppliesToTheGroundTruthOnly) {
  std::string d = test::temp_dir("cli_lipdist_stride");
  const int V = 3;
  std::vector<float> gt(6 * V * 3, 0.f), pred(3 * V * 3, 0.f);
  for (int t = 0; t < 6; ++t) gt[static_cast<size_t>(t * V * 3 + 3 * 1 + 1)] = static_cast<float>(t);  // 60 fps
  for (int t = 0; t < 3; ++t) pred[static_cast<size_t>(t * V * 3 + 3 * 1 + 1)] = static_cast<float>(2 * t);  // 30 fps
  io::write_npy(d + "/gt.npy", io::Array::from_floats(gt, {6, V * 3}));
  io::write_npy(d + "/p.npy", io::Array::from_floats(pred, {3, V * 3}));
  const std::string base = cli() + " lipdist --seq " + d + "/gt.npy:GT --upper-lip 1 --lower-lip 2 --fps 30 --out " + d +
                           "/fig.png --seq " + d + "/p.npy:ours";
  std::string out;
  EXPECT_EQ(test::run_command(base + " --stride 2", &out), 0) << out;
  EXPECT_EQ(slurp(d + "/fig.csv"),
            "frame,time_s,GT,ours\n0,0.000000,0,0\n1,0.033333,2,2\n2,0.066667,4,4\n");
  // Without the stride the 60 fps ground truth is twice as long as the prediction: an error.
  EXPECT_EQ(test::run_command(base, &out), 1) << out;
  EXPECT_NE(out.find("p.npy: has 3 frames, the ground truth 6"), std::string::npos) << out;
}

// Issue 31: train, test and eval on a synth-data folder in a temporary directory, run from
// another working directory, with the configs synth-data wrote there and no path on the
// command line: every path in them is relative to the config's folder (io/config.h), and
// `eval` scores `test`'s outputs with no flag (its test.json names the dataset and stride).
TEST(CliEval, TrainTestEvalOnASynthDataFolderFromAnotherWorkingDirectory) {
  const std::string d = test::temp_dir("cli_synth_paths"), data = d + "/data", elsewhere = d + "/elsewhere";
  fs::create_directories(elsewhere);
  std::string out;
  // 3 subjects (train, val, test), sentences 1..21: sentence 21 is the test split's.
  ASSERT_EQ(test::run_command(cli() + " -q synth-data --out " + data + " --subjects 3 --sentences 21 --heldout 0", &out),
            0)
      << out;
  const std::string in = "cd " + elsewhere + " && " + cli() + " -q ";
  const std::string quick = " epochs 1 max_steps 3 evaluate False";
  ASSERT_EQ(test::run_command(in + "train --config " + data + "/stage1.yaml" + quick, &out), 0) << out;
  EXPECT_TRUE(fs::exists(data + "/runs/stage1/model/model.pth.tar"));
  ASSERT_EQ(test::run_command(in + "test --config " + data + "/stage1.yaml", &out), 0) << out;
  ASSERT_EQ(test::run_command(in + "eval --recon --pred " + data + "/runs/stage1/result", &out), 0) << out;
  EXPECT_NE(out.find("dataset vocaset (ground truth stride 2)"), std::string::npos) << out;
  ASSERT_EQ(test::run_command(in + "train --config " + data + "/stage2.yaml" + quick, &out), 0) << out;
  ASSERT_EQ(test::run_command(in + "test --config " + data + "/stage2.yaml", &out), 0) << out;
  ASSERT_EQ(test::run_command(in + "eval --pred " + data + "/runs/stage2/result --json m.json", &out), 0) << out;
  EXPECT_NE(out.find("dataset vocaset: 1 sequences"), std::string::npos) << out;  // SynthFace_03_sentence21
  const auto j = nlohmann::json::parse(slurp(elsewhere + "/m.json"));
  EXPECT_EQ(j["gt_stride"], 2);
  EXPECT_EQ(j["sequences"], 1);
  for (const auto& s : j["per_sequence"]) EXPECT_LE(std::abs(s["gt_frames"].get<int>() - s["pred_frames"].get<int>()), 1);
  EXPECT_FALSE(fs::exists(elsewhere + "/runs"));  // nothing went to the working directory
}

// Issue 31 item 1: the three tables of `ablate` on a synth-data folder in a temporary
// directory, run from another working directory with the configs synth-data wrote there:
// every variant trains and is measured (no path resolves against the checkout or the working
// directory), the tables are written, and `eval` re-scores a variant's test output with no flag.
TEST(CliAblate, TheThreeTablesOnASynthDataFolderFromAnotherWorkingDirectory) {
  const std::string d = test::temp_dir("cli_ablate_paths"), data = d + "/data", elsewhere = d + "/elsewhere";
  fs::create_directories(elsewhere);
  std::string out;
  ASSERT_EQ(test::run_command(cli() + " -q synth-data --out " + data + " --subjects 3 --sentences 21 --heldout 0", &out),
            0)
      << out;
  // --quick's sizes, 3 steps a stage (the overrides come last), a two-variant codebook grid.
  const std::string cmd = "cd " + elsewhere + " && " + cli() + " -q ablate --table all --data-root ../data --config-dir " +
                          data + " --quick --grid \"N=16,32\" --out runs max_steps 3";
  ASSERT_EQ(test::run_command(cmd, &out), 0) << out;
  for (const char* t : {"table2", "table3", "codebook"}) {
    const std::string csv = slurp(elsewhere + "/runs/" + t + ".csv");
    EXPECT_FALSE(csv.empty()) << t;
    EXPECT_EQ(csv.find("failed"), std::string::npos) << t << ":\n" << csv;
  }
  EXPECT_FALSE(fs::exists(elsewhere + "/data"));  // nothing resolved against the working directory
  // A variant's stage-II test output, re-scored by eval with no flag beyond --pred.
  std::string result;
  for (const auto& e : fs::recursive_directory_iterator(elsewhere + "/runs"))
    if (e.is_directory() && e.path().filename() == "result" && e.path().parent_path().filename() == "stage2") {
      result = e.path().string();
      break;
    }
  ASSERT_FALSE(result.empty()) << "no stage2/result folder under runs/";
  ASSERT_EQ(test::run_command("cd " + elsewhere + " && " + cli() + " eval --pred " + result, &out), 0) << out;
  EXPECT_NE(out.find("dataset vocaset: 1 sequences"), std::string::npos) << out;
}
