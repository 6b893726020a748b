// `codetalker rig solve` end to end: the facecap rig's frames to JSON, Live Link CSV and the
// rig scene animated (.glb, its weights channel equal to the JSON's weights), and bad input (a rig without morph targets, a frame width not the rig's, NaN frames, a corrupt
// rig file): exit 1 naming the file and the problem, nothing written.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "../export/glb_parse.h"
#include "codetalker/io/audio.h"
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

TEST_F(RigCli, WritesTheRigSceneWithAWeightsAnimationAndTheSpeech) {
  const int64_t T = 45;
  const std::string frames = write_frames("anim.npy", T);
  const std::string wav = dir_ + "/speech.wav";
  io::write_wav(wav, std::vector<float>(24000, 0.01f), 16000);  // 1.5 s: the 45 frames at 30 fps
  std::string output;
  ASSERT_EQ(test::run_command("'" + test::cli_path() + "' rig solve --rig '" + facecap_ + "' --vertices '" + frames +
                                  "' --wav '" + wav + "' --interpolation step --out '" + dir_ + "/w.glb'",
                              &output),
            0)
      << output;
  EXPECT_NE(output.find("4 meshes (1 animated)"), std::string::npos) << output;
  ASSERT_EQ(solve(facecap_, frames, dir_ + "/w.json", &output), 0) << output;
  const std::vector<uint8_t> jb = io::read_file(dir_ + "/w.json");
  const nlohmann::json j = nlohmann::json::parse(jb.begin(), jb.end());
  const std::vector<uint8_t> bytes = io::read_file(dir_ + "/w.glb");
  const test::Glb g = test::parse(std::string(bytes.begin(), bytes.end()));
  ASSERT_EQ(g.doc["nodes"].size(), 4u);
  EXPECT_EQ(g.doc["extras"]["audio"], "w.wav");
  EXPECT_TRUE(fs::exists(dir_ + "/w.wav"));
  // The head keeps its 52 targets with their names; its channel holds the solved weights.
  const nlohmann::json& head = g.doc["meshes"][2];
  EXPECT_EQ(head["name"], "head");
  ASSERT_EQ(head["primitives"][0]["targets"].size(), 52u);
  EXPECT_EQ(head["extras"]["targetNames"], j["names"]);
  ASSERT_EQ(g.doc["animations"][0]["channels"].size(), 1u);
  const nlohmann::json& channel = g.doc["animations"][0]["channels"][0];
  EXPECT_EQ(channel["target"]["node"], 2);
  const nlohmann::json& sampler = g.doc["animations"][0]["samplers"][channel["sampler"].get<size_t>()];
  EXPECT_EQ(sampler["interpolation"], "STEP");
  const std::vector<float> times = g.floats(sampler["input"]), w = g.floats(sampler["output"]);
  ASSERT_EQ(times.size(), size_t(T));
  EXPECT_FLOAT_EQ(times[30], 1.0f);
  ASSERT_EQ(w.size(), size_t(T) * 52);
  for (int64_t t = 0; t < T; ++t)
    for (size_t k = 0; k < 52; ++k)
      ASSERT_NEAR(w[size_t(t) * 52 + k], j["weights"][size_t(t)][k].get<double>(), 1e-6) << t << " " << k;
  // The morph targets are the rig's own: jawOpen's deltas as read.
  const io::Scene scene = io::read_scene(facecap_);
  size_t jaw = 0;
  while (scene.meshes[2].targets[jaw].name != "jawOpen") ++jaw;
  const std::vector<float> d = g.floats(head["primitives"][0]["targets"][jaw]["POSITION"]);
  EXPECT_EQ(d, scene.meshes[2].targets[jaw].deltas);
  test::expect_bounds(g, head["primitives"][0]["targets"][jaw]["POSITION"]);
  // The eyes and teeth have no morph targets: still.
  for (size_t m : {0u, 1u, 3u}) EXPECT_FALSE(g.doc["meshes"][m]["primitives"][0].contains("targets")) << m;

  // --wav beside a .json is refused before any work.
  EXPECT_EQ(test::run_command("'" + test::cli_path() + "' rig solve --rig '" + facecap_ + "' --vertices '" + frames +
                                  "' --wav '" + wav + "' --out '" + dir_ + "/x.json'",
                              &output),
            1);
  EXPECT_NE(output.find("--wav"), std::string::npos) << output;
  EXPECT_FALSE(fs::exists(dir_ + "/x.json"));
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
    const std::string out = dir_ + (i % 3 == 0 ? "/out.json" : i % 3 == 1 ? "/out.csv" : "/out.glb");
    std::string output;
    EXPECT_EQ(solve(c.rig, c.frames, out, &output), 1) << c.what << ": " << output;
    EXPECT_NE(output.find(c.needle), std::string::npos) << c.what << ": " << output;
    EXPECT_FALSE(fs::exists(out)) << c.what;
  }
  for (const char* out : {"w.txt", "w.gltf"}) {  // formats it does not write: refused before any work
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
