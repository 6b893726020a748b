// Speech straight to a user's character, as whole `codetalker` processes on the bundled model:
// predict --retarget (the fit cached beside the mesh and reused), predict --rig (the weights equal
// `retarget apply` + `rig solve` of the model's own animation), demo --character, and render
// framing a mesh of any size and place; bad input refused with nothing written.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "codetalker/io/audio.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/render/png.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

namespace {

const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";
std::string cli() { return "'" + test::cli_path() + "'"; }
std::string root() { return test::source_dir(); }
std::string face() { return root() + "/models/synth_face.ply"; }

// The bundled face x100, moved: the same head in centimetres somewhere in a scene.
io::Mesh big_face() {
  io::Mesh m = io::read_mesh(face());
  for (size_t i = 0; i < m.vertices.size(); ++i) m.vertices[i] = m.vertices[i] * 100.f + (i % 3 == 0 ? 30.f : i % 3 == 1 ? 150.f : -20.f);
  return m;
}

std::vector<float> floats(const std::string& npy, int64_t* rows = nullptr) {
  const io::Array a = io::read_npy(npy);
  if (rows) *rows = a.shape.at(0);
  return a.to_floats();
}

nlohmann::json read_json(const std::string& path) {
  const auto b = io::read_file(path);
  return nlohmann::json::parse(b.begin(), b.end());
}

class CliCharacter : public ::testing::Test {
 protected:
  void SetUp() override {
    if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
    if (!fs::exists(root() + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
    dir_ = test::temp_dir("cli_character");
    wav_ = dir_ + "/speech.wav";
    std::vector<float> speech(24000);
    for (size_t i = 0; i < speech.size(); ++i) speech[i] = 0.3f * float(std::sin(0.05 * double(i)) * std::sin(0.0004 * double(i)));
    io::write_wav(wav_, speech, 16000);
  }
  std::string predict() const {
    return cli() + " -q predict --config " + root() + "/config/synth/stage2.yaml --checkpoint " + root() +
           "/models/synth_stage2.pth.tar --vqvae " + root() + "/models/synth_stage1.pth.tar --wav2vec2 " + root() +
           "/config/synth/wav2vec2 --template " + face() + " --wav " + wav_ + " --condition SynthFace_01";
  }
  std::string facecap() {
    const std::string src = test::shared_path(kFacecap);
    if (src.empty()) return "";
    const std::string rig = dir_ + "/facecap.glb";  // a copy: the fit is cached beside it
    if (!fs::exists(rig)) fs::copy_file(src, rig);
    return rig;
  }
  std::string dir_, wav_;
};

TEST_F(CliCharacter, PredictRetargetWritesTheTargetsAnimationAndCachesTheFit) {
  const std::string target = dir_ + "/head.ply";
  io::write_ply(target, big_face());
  std::string log;
  ASSERT_EQ(test::run_command(predict() + " --retarget " + target + " --out " + dir_ + "/head.npy --vertices-out " + dir_ +
                                  "/own.npy --obj-dir " + dir_ + "/frames",
                              &log),
            0)
      << log;
  int64_t T = 0;
  const std::vector<float> own = floats(dir_ + "/own.npy", &T), head = floats(dir_ + "/head.npy");
  const io::Mesh m = io::read_mesh(face());
  ASSERT_EQ(own.size(), static_cast<size_t>(T) * m.vertices.size());
  ASSERT_EQ(head.size(), own.size()) << "the same topology";
  // The target is the face x100 and moved: its motion is the model's x100 (up to the fit).
  double motion = 0, error = 0;
  for (int64_t t = 0; t < T; ++t)
    for (size_t k = 0; k < m.vertices.size(); ++k) {
      const size_t i = static_cast<size_t>(t) * m.vertices.size() + k;
      const double want = 100.0 * (own[i] - m.vertices[k]), got = head[i] - 100.0 * m.vertices[k] - (k % 3 == 0 ? 30 : k % 3 == 1 ? 150 : -20);
      motion += want * want, error += (got - want) * (got - want);
    }
  ASSERT_GT(motion, 0);
  EXPECT_LT(std::sqrt(error / motion), 0.05) << "relative RMS error of the transferred motion";
  EXPECT_EQ(static_cast<int64_t>(std::distance(fs::directory_iterator(dir_ + "/frames"), fs::directory_iterator())), T);
  // The fit was cached beside the mesh, and the next run reuses it (says no "fitting").
  int fits = 0;
  for (const auto& e : fs::directory_iterator(dir_))
    if (e.path().extension() == ".fit") ++fits;
  EXPECT_EQ(fits, 1);
  const std::string verbose = predict().replace(predict().find(" -q "), 4, " ");
  ASSERT_EQ(test::run_command(verbose + " --retarget " + target + " --out " + dir_ + "/again.npy", &log), 0) << log;
  EXPECT_EQ(log.find("fitting"), std::string::npos) << log;
  EXPECT_EQ(floats(dir_ + "/again.npy"), head);
}

TEST_F(CliCharacter, PredictRigWritesWeightsEqualToRetargetApplyAndRigSolve) {
  const std::string rig = facecap();
  if (rig.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  std::string log;
  ASSERT_EQ(test::run_command(predict() + " --rig " + rig + " --out " + dir_ + "/w.json --vertices-out " + dir_ + "/own.npy", &log), 0)
      << log;
  ASSERT_EQ(test::run_command(predict() + " --rig " + rig + " --out " + dir_ + "/w.csv", &log), 0) << log;
  std::string fit;
  for (const auto& e : fs::directory_iterator(dir_))
    if (e.path().extension() == ".fit") fit = e.path().string();
  ASSERT_FALSE(fit.empty()) << "the fit is cached beside the rig";
  // The same by hand: the model's animation retargeted with that FIT, then solved.
  ASSERT_EQ(test::run_command(cli() + " -q retarget apply --fit " + fit + " --vertices " + dir_ + "/own.npy --out " + dir_ +
                                  "/head.npy",
                              &log),
            0)
      << log;
  ASSERT_EQ(test::run_command(cli() + " -q rig solve --rig " + rig + " --vertices " + dir_ + "/head.npy --out " + dir_ +
                                  "/by_hand.json",
                              &log),
            0)
      << log;
  const nlohmann::json w = read_json(dir_ + "/w.json"), by_hand = read_json(dir_ + "/by_hand.json");
  EXPECT_EQ(w["weights"], by_hand["weights"]);
  EXPECT_EQ(w["names"].size(), 52u);
  EXPECT_EQ(w["fps"], 30.0);
  std::ifstream csv(dir_ + "/w.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("Timecode,BlendShapeCount,EyeBlinkLeft,", 0), 0u) << header;
  // With --fit the same FIT gives the same weights.
  ASSERT_EQ(test::run_command(predict() + " --rig " + rig + " --fit " + fit + " --out " + dir_ + "/w2.json", &log), 0) << log;
  EXPECT_EQ(read_json(dir_ + "/w2.json")["weights"], w["weights"]);

  // .glb: the rig scene animated by the weights, the speech beside it.
  ASSERT_EQ(test::run_command(predict() + " --rig " + rig + " --out " + dir_ + "/glb/w.glb", &log), 0) << log;
  EXPECT_GT(fs::file_size(dir_ + "/glb/w.glb"), 100000u);
  EXPECT_TRUE(fs::exists(dir_ + "/glb/w.wav")) << "the speech beside the .glb";

  // Refused before any work, nothing written: an extension that names no weights format, .gltf,
  // --fit without --rig, a FIT of another mesh.
  const std::string bad = dir_ + "/bad";
  fs::create_directories(bad);
  struct Case { std::string args, needle; };
  const std::string other = dir_ + "/other.ply";
  io::write_ply(other, big_face());
  ASSERT_EQ(test::run_command(predict() + " --retarget " + other + " --out " + dir_ + "/other.npy", &log), 0) << log;
  std::string other_fit;
  for (const auto& e : fs::directory_iterator(dir_))
    if (e.path().extension() == ".fit" && e.path().string().find("other.ply") != std::string::npos) other_fit = e.path().string();
  ASSERT_FALSE(other_fit.empty());
  for (const Case& c : {Case{" --rig " + rig + " --out " + bad + "/w.txt", "unknown weights format"},
                        Case{" --rig " + rig + " --out " + bad + "/w.gltf", "use .glb"},
                        Case{" --fit " + fit + " --out " + bad + "/w.json", "--fit"},
                        Case{" --rig " + rig + " --fit " + other_fit + " --out " + bad + "/w.json", "not the rig's mesh"}}) {
    EXPECT_NE(test::run_command(predict() + c.args, &log), 0) << c.args << "\n" << log;
    EXPECT_NE(log.find(c.needle), std::string::npos) << c.args << "\n" << log;
    EXPECT_TRUE(fs::is_empty(bad)) << c.args;
  }
}

// The foreground box of a PNG on black: the rendered head's extent.
struct Extent { int x0 = 1 << 30, y0 = 1 << 30, x1 = -1, y1 = -1; };
Extent foreground(const std::string& png) {
  const render::Image img = render::read_png(png);
  Extent e;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const uint8_t* p = img.pixel(x, y);
      if (p[0] || p[1] || p[2]) e.x0 = std::min(e.x0, x), e.y0 = std::min(e.y0, y), e.x1 = std::max(e.x1, x), e.y1 = std::max(e.y1, y);
    }
  return e;
}

TEST_F(CliCharacter, RenderFramesAMeshOfAnySizeAndPlace) {
  const io::Mesh m = big_face();
  const std::string mesh = dir_ + "/big.ply", anim = dir_ + "/big.npy";
  io::write_ply(mesh, m);
  io::write_npy(anim, io::Array::from_floats(m.vertices, {1, static_cast<int64_t>(m.vertices.size())}));
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q render --mesh " + mesh + " --vertices " + anim + " --size 200 --frames-dir " + dir_ +
                                  "/png",
                              &log),
            0)
      << log;
  const Extent e = foreground(dir_ + "/png/frame_000000.png");
  const int side = std::max(e.x1 - e.x0, e.y1 - e.y0) + 1;
  EXPECT_GT(side, 0.7 * 200) << "the head fills the frame";
  EXPECT_LT(side, 0.9 * 200);
  EXPECT_NEAR(0.5 * (e.x0 + e.x1), 100, 6);
  EXPECT_NEAR(0.5 * (e.y0 + e.y1), 100, 6);
}

TEST_F(CliCharacter, DemoCharacterRendersTheRigBesideTheFace) {
  const std::string rig = facecap();
  if (rig.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  std::string log;
  const std::string out = dir_ + "/demo";
  ASSERT_EQ(test::run_command(cli() + " -q demo --text 'Speech driven animation.' --character " + rig + " --out " + out, &log), 0)
      << log;
  EXPECT_GT(fs::file_size(out + "/out.mp4"), 10000u);
  EXPECT_GT(fs::file_size(out + "/character.mp4"), 10000u);
  const nlohmann::json w = read_json(out + "/character.json");
  EXPECT_EQ(w["names"].size(), 52u);
  int64_t T = 0;
  floats(out + "/out.npy", &T);
  ASSERT_EQ(w["weights"].size(), static_cast<size_t>(T)) << "a weight row per frame of the bundled face";
  const auto names = w["names"].get<std::vector<std::string>>();
  float most = 0;  // of the jaw's and the mouth's targets: the character speaks
  for (const auto& row : w["weights"])
    for (size_t k = 0; k < names.size(); ++k)
      if (names[k].rfind("jaw", 0) == 0 || names[k].rfind("mouth", 0) == 0) most = std::max(most, row[k].get<float>());
  EXPECT_GT(most, 0.2f) << "the character's mouth moves with the speech";
}

TEST_F(CliCharacter, BenchRigHasTheEndToEndPredictRigRow) {
  const std::string rig = facecap();
  if (rig.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  std::string out;
  ASSERT_EQ(test::run_command(cli() + " -q bench --rig --rig-file " + rig, &out), 0) << out;
  const size_t table = out.find("predict --rig end to end");
  ASSERT_NE(table, std::string::npos) << out;
  const size_t at = out.find("\nfacecap.glb head", table);
  ASSERT_NE(at, std::string::npos) << out;
  std::istringstream line(out.substr(at + 18, out.find('\n', at + 1) - at - 18));
  std::string speech;
  double load = 0, fit = 0, cached = 0, predict = 0, solve = 0, total = 0;
  ASSERT_TRUE(line >> speech >> load >> fit >> cached >> predict >> solve >> total) << out.substr(at, 200);
  EXPECT_GT(fit, cached) << "the first fit is computed, the second read from its cache";
  EXPECT_GT(predict, 0);
  EXPECT_NEAR(total, load + cached + predict + solve, 0.02);
}

}  // namespace
