// `codetalker rig solve` end to end: the facecap rig's frames to JSON and Live Link CSV, and
// bad input (a rig without morph targets, a frame width not the rig's, NaN frames, a corrupt
// rig file): exit 1 naming the file and the problem, nothing written.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/rig.h"
#include "rig_curves.h"
#include "test_support.h"

namespace codetalker {
namespace {

namespace fs = std::filesystem;
const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

class RigCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
    facecap_ = test::shared_path(kFacecap);
    if (facecap_.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
    dir_ = test::temp_dir("rig_cli");
  }
  // Frames of the facecap head posed by the known curves (T frames), as .npy.
  std::string write_frames(const std::string& name, int64_t T, int64_t drop_vertices = 0, bool nan = false) {
    static const rig::Rig r = rig::Rig::load(facecap_);
    std::vector<float> frames = test::frames_of(r, test::known_weight_curves(T, r.num_targets()), T);
    const int64_t W = r.num_vertices() * 3 - 3 * drop_vertices;
    std::vector<float> kept;
    for (int64_t t = 0; t < T; ++t)
      kept.insert(kept.end(), frames.begin() + t * r.num_vertices() * 3, frames.begin() + t * r.num_vertices() * 3 + W);
    if (nan) kept[kept.size() / 2] = NAN;
    const std::string path = dir_ + "/" + name;
    io::write_npy(path, io::Array::from_floats(kept, {T, W}));
    return path;
  }
  int solve(const std::string& rig, const std::string& frames, const std::string& out, std::string* output) {
    return test::run_command("'" + test::cli_path() + "' rig solve --rig '" + rig + "' --vertices '" + frames +
                                 "' --out '" + out + "'",
                             output);
  }
  std::string facecap_, dir_;
};

TEST_F(RigCli, SolvesFacecapFramesToJsonAndCsv) {
  const std::string frames = write_frames("anim.npy", 90);
  std::string output;
  ASSERT_EQ(solve(facecap_, frames, dir_ + "/w.json", &output), 0) << output;
  EXPECT_NE(output.find("residual"), std::string::npos) << output;
  EXPECT_NE(output.find("at 0"), std::string::npos) << output;
  ASSERT_EQ(solve(facecap_, frames, dir_ + "/w.csv", &output), 0) << output;
  const std::vector<uint8_t> bytes = io::read_file(dir_ + "/w.json");
  const nlohmann::json j = nlohmann::json::parse(bytes.begin(), bytes.end());
  EXPECT_EQ(j["weights"].size(), 90u);
  EXPECT_LT(j["report"]["residual_percent"].get<double>(), 0.5);
  std::ifstream csv(dir_ + "/w.csv");
  std::string line;
  int rows = -1;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 90);
}

TEST_F(RigCli, RefusesBadInputAndWritesNothing) {
  const std::string good = write_frames("good.npy", 4);
  struct Case {
    std::string what, rig, frames, needle;
  };
  // A rig without morph targets: a plain mesh (the bundled face).
  const std::string plain = test::source_dir() + "/models/synth_face.ply";
  // A corrupt rig: the facecap file cut in half.
  const std::vector<uint8_t> bytes = io::read_file(facecap_);
  const std::string corrupt = dir_ + "/corrupt.glb";
  io::write_file_atomic(corrupt, bytes.data(), bytes.size() / 2);
  const std::vector<Case> cases = {
      {"no morph targets", plain, good, "no morph targets"},
      {"frame width", facecap_, write_frames("narrow.npy", 4, 1), "narrow.npy"},
      {"NaN frames", facecap_, write_frames("nan.npy", 4, 0, true), "NaN"},
      {"corrupt rig", corrupt, good, "corrupt.glb"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    const std::string out = dir_ + (i % 2 ? "/out.csv" : "/out.json");
    std::string output;
    EXPECT_EQ(solve(c.rig, c.frames, out, &output), 1) << c.what << ": " << output;
    EXPECT_NE(output.find(c.needle), std::string::npos) << c.what << ": " << output;
    EXPECT_FALSE(fs::exists(out)) << c.what;
  }
  for (const char* out : {"w.txt", "w.glb"}) {  // formats it does not write: refused before any work
    std::string output;
    EXPECT_EQ(solve(facecap_, good, dir_ + "/" + out, &output), 1) << out;
    EXPECT_NE(output.find(out), std::string::npos) << output;
    EXPECT_FALSE(fs::exists(dir_ + "/" + out));
  }
  for (const auto& e : fs::directory_iterator(dir_))  // no temporaries left behind
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
}

}  // namespace
}  // namespace codetalker
