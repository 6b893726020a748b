// From speech to the facecap rig (issue 30, "From speech"): the bundled demo clip (the CLI's
// `demo`), the bundled head fitted onto facecap's head and its motion moved there
// (retarget), then solved for facecap's 52 weights (rig::Rig): jawOpen follows the source's
// mouth aperture, every weight in [0, 1], and the residual as measured (docs/RIG.md: this
// synthetic motion lies outside the span of facecap's 52 shapes, so the residual is above
// the 15 % whatever the weights). The same gate for a model trained on real faces
// (the released VOCASET checkpoints) runs where CODETALKER_OFFICIAL names them; the chain it
// takes (FLAME topology, `predict --rig`) runs on the golden official-layout checkpoints always.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "test_support.h"

namespace codetalker {
namespace {

const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

// The distance of a landmark pair (upper_lip / lower_lip of the template's default set) per
// frame: the source's lip aperture.
std::vector<double> lip_aperture(const std::vector<float>& frames, int64_t T, int64_t vertices) {
  int64_t upper = -1, lower = -1;
  for (const auto& l : retarget::default_landmarks(test::source_dir() + "/models/landmarks", vertices)) {
    if (l.name == "upper_lip") upper = l.source_vertex;
    if (l.name == "lower_lip") lower = l.source_vertex;
  }
  EXPECT_GE(upper, 0);
  EXPECT_GE(lower, 0);
  std::vector<double> aperture;
  if (upper < 0 || lower < 0) return aperture;
  const int64_t width = 3 * vertices;
  for (int64_t t = 0; t < T; ++t) {
    const float* f = frames.data() + t * width;
    aperture.push_back(std::sqrt(std::pow(f[3 * upper] - f[3 * lower], 2) + std::pow(f[3 * upper + 1] - f[3 * lower + 1], 2) +
                                 std::pow(f[3 * upper + 2] - f[3 * lower + 2], 2)));
  }
  return aperture;
}


TEST(RigChain, DemoClipOntoFacecap) {
  if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
  const std::string facecap = test::shared_path(kFacecap);
  if (facecap.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  const std::string dir = test::temp_dir("rig_chain");
  std::string output;
  ASSERT_EQ(test::run_command("'" + test::cli_path() + "' -q demo --no-video --out '" + dir + "/demo'", &output), 0) << output;
  const io::Array clip = io::read_npy(dir + "/demo/out.npy");
  const std::vector<float> frames = clip.to_floats();
  const int64_t T = clip.shape[0], width = static_cast<int64_t>(frames.size()) / T;

  const std::string root = test::source_dir();
  const io::Mesh source = io::read_mesh(root + "/models/synth_face.ply");
  ASSERT_EQ(width, 3 * source.num_vertices());
  const io::Scene scene = io::read_scene(facecap);
  const io::SceneMesh& head = scene.meshes[io::pick_scene_mesh(scene, "")];
  const retarget::Retarget rt(retarget::fit(source, "synth_face.ply", head.as_mesh(), facecap, head.name, {}));
  ASSERT_EQ(rt.target_vertices(), head.num_vertices());  // an open slit: nothing cut
  const std::vector<float> moved = rt.apply(frames.data(), T, width);

  const rig::Rig rig = rig::Rig::load(facecap);
  const rig::Solution s = rig.solve(moved.data(), T, 3 * rt.target_vertices());
  for (float w : s.weights) ASSERT_TRUE(w >= 0 && w <= 1) << w;
  // The source's aperture: its central lip pair (the default landmarks upper_lip / lower_lip).
  const std::vector<double> aperture = lip_aperture(frames, T, source.num_vertices());
  ASSERT_EQ(static_cast<int64_t>(aperture.size()), T);
  size_t jaw = s.names.size();
  for (size_t k = 0; k < s.names.size(); ++k)
    if (s.names[k] == "jawOpen") jaw = k;
  ASSERT_LT(jaw, s.names.size());
  std::vector<double> jaw_open;
  for (int64_t t = 0; t < T; ++t) jaw_open.push_back(s.frame(t)[jaw]);
  EXPECT_GE(test::correlation(aperture, jaw_open), 0.85);
  // The jaw opens: facecap's lower teeth and tongue (pieces inside its head mesh) follow the
  // jaw, so jawOpen is not held back by them (its largest weight was 0.09 while they stayed).
  EXPECT_GE(*std::max_element(jaw_open.begin(), jaw_open.end()), 0.3);
  // Measured 36.5 % (67.8 % while the teeth stayed still); the issue asks for <= 15 %, which
  // this synthetic motion cannot reach on facecap: the unbounded least-squares fit of all 52
  // targets leaves 33.4 % (docs/RIG.md). A guard against worse.
  EXPECT_LE(s.report.residual_percent, 38) << "residual " << s.report.residual_percent << " %";
  std::printf("chain: %lld frames, residual %.1f %% of the motion, jawOpen/aperture correlation %.3f\n",
              static_cast<long long>(T), s.report.residual_percent, test::correlation(aperture, jaw_open));
}

// One `codetalker predict --rig` of a VOCASET-layout release (root/vocaset/vocaset_stage{1,2}
// .pth.tar, root/facebook/wav2vec2-base-960h; its config/vocaset/stage2.yaml, else ours) on
// VOCA's FLAME template and a real VOCASET recording, onto a copy of facecap (the fit is cached
// beside it): the weights file, and the model's own frames.
struct OfficialChain {
  nlohmann::json weights;
  std::vector<float> own;
  int64_t frames = 0, vertices = 0;
  std::string rig, dir;
};

bool run_official_chain(const std::string& root, const std::string& name, OfficialChain* c) {
  const std::string facecap = test::shared_path(kFacecap);
  const std::string flame = test::shared_path("data/TimoBolkart+voca/template/FLAME_sample.ply");
  const std::string wav = test::shared_path("data/tbesnier+ScanTalk/branch-federico/FaceTalk_170725_00137_TA_sentence01.wav");
  if (facecap.empty() || flame.empty() || wav.empty()) return false;
  namespace fs = std::filesystem;
  c->dir = test::temp_dir(name);
  c->rig = c->dir + "/facecap.glb";
  fs::copy_file(facecap, c->rig);
  std::string config = root + "/config/vocaset/stage2.yaml";
  if (!fs::exists(config)) config = test::source_dir() + "/config/vocaset/stage2.yaml";
  std::string log;
  EXPECT_EQ(test::run_command("'" + test::cli_path() + "' -q predict --config '" + config + "' --checkpoint '" + root +
                                  "/vocaset/vocaset_stage2.pth.tar' --vqvae '" + root + "/vocaset/vocaset_stage1.pth.tar' --wav2vec2 '" +
                                  root + "/facebook/wav2vec2-base-960h' --wav '" + wav + "' --template '" + flame +
                                  "' --condition FaceTalk_170725_00137_TA --rig '" + c->rig + "' --out '" + c->dir +
                                  "/w.json' --vertices-out '" + c->dir + "/own.npy'",
                              &log),
            0)
      << log;
  if (!fs::exists(c->dir + "/w.json") || !fs::exists(c->dir + "/own.npy")) return true;
  const auto bytes = io::read_file(c->dir + "/w.json");
  c->weights = nlohmann::json::parse(bytes.begin(), bytes.end());
  const io::Array own = io::read_npy(c->dir + "/own.npy");
  c->own = own.to_floats();
  c->frames = own.shape.at(0);
  c->vertices = io::read_mesh(flame).num_vertices();
  return true;
}

// The chain a VOCASET model takes to a rig, on the golden official-layout checkpoints (the
// real 5,023 FLAME vertices, random weights: the motion means nothing, the plumbing is what is
// checked): weights for every frame of the model's own animation, inside [0, 1], and the
// reported residual is that of the weights against the model's motion moved onto the rig's
// mesh by the cached fit (the number the gate reads).
TEST(RigChain, OfficialLayoutCheckpointsOntoFacecap) {
  if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
  const std::string root = test::shared_path("golden/ckpt-tiny-real");
  if (root.empty()) CT_SHARED_ABSENT << "shared/golden/ckpt-tiny-real absent";
  OfficialChain c;
  if (!run_official_chain(root, "rig_chain_official_layout", &c)) CT_SHARED_ABSENT << "shared data files absent";
  ASSERT_FALSE(c.weights.is_null());
  ASSERT_EQ(c.frames, static_cast<int64_t>(c.weights["weights"].size()));
  ASSERT_EQ(static_cast<int64_t>(c.own.size()), c.frames * 3 * c.vertices);
  const rig::Rig rig = rig::Rig::load(c.rig);
  const auto names = c.weights["names"].get<std::vector<std::string>>();
  ASSERT_EQ(names, rig.names());
  // The fit cached beside the rig: the one predict used.
  std::string fit;
  for (const auto& e : std::filesystem::directory_iterator(c.dir))
    if (e.path().extension() == ".fit") fit = e.path().string();
  ASSERT_FALSE(fit.empty());
  const retarget::Retarget rt(fit);
  const std::vector<float> moved = rt.apply(c.own.data(), c.frames, 3 * c.vertices);
  const std::vector<float> zero(rig.num_targets(), 0.f);
  const std::vector<float> base = rig.pose(zero.data());
  double motion2 = 0, residual2 = 0;
  for (int64_t t = 0; t < c.frames; ++t) {
    std::vector<float> w = c.weights["weights"][t].get<std::vector<float>>();
    ASSERT_EQ(static_cast<int64_t>(w.size()), rig.num_targets());
    for (float x : w) ASSERT_TRUE(x >= 0 && x <= 1) << x;
    const std::vector<float> posed = rig.pose(w.data());
    for (size_t i = 0; i < posed.size(); ++i) {
      const double m = moved[t * posed.size() + i] - base[i];
      motion2 += m * m;
      residual2 += std::pow(moved[t * posed.size() + i] - posed[i], 2);
    }
  }
  ASSERT_GT(motion2, 0);
  // The file holds the weights rounded to 6 decimals, and the pose is float32 arithmetic.
  EXPECT_NEAR(c.weights["report"]["residual_percent"].get<double>(), 100 * std::sqrt(residual2 / motion2), 0.001);
}

// Issue 30's from-speech gate for a model of real faces: set CODETALKER_OFFICIAL to the folder
// of the released files (the original repository's layout: vocaset/vocaset_stage{1,2}.pth.tar,
// facebook/wav2vec2-base-960h/config.json). Not here: they are not in this project or in
// ../shared (their licence), so this test is skipped, saying so, unless they are given.
TEST(RigChain, OfficialVocasetModelOntoFacecap) {
  if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
  const char* root = std::getenv("CODETALKER_OFFICIAL");
  if (!root || !*root)
    GTEST_SKIP() << "CODETALKER_OFFICIAL is not set: give it the released VOCASET checkpoints' folder to check "
                    "issue 30's from-speech gate (residual <= 15 %, jawOpen follows the lips)";
  OfficialChain c;
  if (!run_official_chain(root, "rig_chain_official", &c)) CT_SHARED_ABSENT << "shared data files absent";
  ASSERT_FALSE(c.weights.is_null());
  const auto names = c.weights["names"].get<std::vector<std::string>>();
  const auto jaw = std::find(names.begin(), names.end(), "jawOpen");
  ASSERT_NE(jaw, names.end());
  std::vector<double> jaw_open;
  for (const auto& row : c.weights["weights"]) {
    for (const auto& x : row) ASSERT_TRUE(x.get<double>() >= 0 && x.get<double>() <= 1);
    jaw_open.push_back(row[jaw - names.begin()].get<double>());
  }
  const std::vector<double> aperture = lip_aperture(c.own, c.frames, c.vertices);
  ASSERT_EQ(aperture.size(), jaw_open.size());
  const double r = test::correlation(aperture, jaw_open), residual = c.weights["report"]["residual_percent"].get<double>();
  std::printf("official chain: %lld frames, residual %.1f %% of the motion, jawOpen/aperture correlation %.3f\n",
              static_cast<long long>(c.frames), residual, r);
  EXPECT_GE(r, 0.85);
  EXPECT_LE(residual, 15);
}

}  // namespace
}  // namespace codetalker
