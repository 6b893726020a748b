// The blendshape rig solver (src/rig): the bounded QP's optimality, known weights recovered
// on a synthetic rig and on the facecap rig (52 ARKit targets), streaming = batch, the ARKit
// name mapping, and the JSON / Live Link CSV files.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "../../src/rig/box_qp.h"
#include "codetalker/io/error.h"
#include "codetalker/rig.h"
#include "codetalker/rig/arkit.h"
#include "codetalker/rig/blinks.h"
#include "codetalker/rig/weights_file.h"
#include "rig_curves.h"
#include "test_support.h"

namespace codetalker {
namespace {

const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

// A random rig: V vertices, K targets of which the ones in `zero` have all-zero deltas.
rig::Blendshapes synthetic_rig(int64_t V, int64_t K, const std::vector<int64_t>& zero, uint32_t seed = 7) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.f, 1.f);
  rig::Blendshapes s;
  s.source = "synthetic";
  for (int64_t i = 0; i < V * 3; ++i) s.base.push_back(10.f + n(rng));  // far from the origin on purpose
  for (int64_t k = 0; k < K; ++k) {
    std::vector<float> d(static_cast<size_t>(V * 3), 0.f);
    if (std::find(zero.begin(), zero.end(), k) == zero.end())
      for (float& v : d) v = 0.01f * n(rng);
    s.deltas.push_back(d);
    s.names.push_back("shape" + std::to_string(k));
  }
  return s;
}

TEST(RigBoxQp, SolutionMeetsTheOptimalityConditions) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 20; ++trial) {
    const int K = 12;
    Eigen::MatrixXd M(K + 3, K);
    for (int i = 0; i < M.size(); ++i) M.data()[i] = n(rng);
    const Eigen::MatrixXd H = M.transpose() * M;
    Eigen::VectorXd b(K);
    for (int i = 0; i < K; ++i) b[i] = 3 * n(rng);  // many bounds active
    Eigen::VectorXd w = Eigen::VectorXd::Constant(K, 0.5);
    rig::BoxQpOptions o;
    o.tolerance = 1e-12;
    rig::solve_box_qp(H, b, w, o);
    const Eigen::VectorXd g = H * w - b;
    int bounded = 0;
    for (int i = 0; i < K; ++i) {
      ASSERT_GE(w[i], 0.0);
      ASSERT_LE(w[i], 1.0);
      if (w[i] <= 0) {
        EXPECT_GE(g[i], -1e-8) << i;
        ++bounded;
      } else if (w[i] >= 1) {
        EXPECT_LE(g[i], 1e-8) << i;
        ++bounded;
      } else {
        EXPECT_NEAR(g[i], 0.0, 1e-8) << i;
      }
    }
    if (trial == 0) {
      EXPECT_GT(bounded, 0);
    }
  }
}

TEST(Rig, SyntheticRigRecoversKnownWeightsAndLeavesZeroTargetsAtZero) {
  rig::SolveOptions o;
  o.smooth = 0.001;
  o.sparsity = 0;
  const rig::Rig r(synthetic_rig(300, 10, {3, 8}), o);
  ASSERT_EQ(r.inactive(), (std::vector<std::string>{"shape3", "shape8"}));
  const int64_t T = 120, K = 10;
  std::vector<float> truth = test::known_weight_curves(T, K);
  const std::vector<float> frames = test::frames_of(r, truth, T);
  const rig::Solution s = r.solve(frames.data(), T, r.num_vertices() * 3, "synthetic frames");
  ASSERT_EQ(s.num_frames, T);
  double worst = 0;
  for (int64_t t = 0; t < T; ++t)
    for (int64_t k = 0; k < K; ++k) {
      const float got = s.frame(t)[k];
      if (k == 3 || k == 8) ASSERT_EQ(got, 0.f);
      else worst = std::max(worst, double(std::abs(got - truth[static_cast<size_t>(t * K + k)])));
    }
  EXPECT_LT(worst, 2e-3);
  EXPECT_LT(s.report.residual_percent, 0.1);
  EXPECT_GT(s.report.at_zero_percent, 5.0);  // the curves dwell at both bounds
  EXPECT_GT(s.report.at_one_percent, 5.0);
  EXPECT_EQ(s.report.inactive.size(), 2u);
}

TEST(Rig, StreamingSolveGivesTheBatchWeights) {
  const rig::Rig batch(synthetic_rig(200, 8, {}));
  rig::Rig stream = batch;
  const int64_t T = 40, K = 8, W = batch.num_vertices() * 3;
  const std::vector<float> frames = test::frames_of(batch, test::known_weight_curves(T, K), T);
  const rig::Solution s = batch.solve(frames.data(), T, W);
  for (int pass = 0; pass < 2; ++pass) {  // reset() starts a new stream
    for (int64_t t = 0; t < T; ++t) {
      const std::vector<float> w = stream.solve_next(frames.data() + t * W);
      for (int64_t k = 0; k < K; ++k) ASSERT_NEAR(w[static_cast<size_t>(k)], s.frame(t)[k], 1e-4) << t << " " << k;
    }
    stream.reset();
  }
}

TEST(Rig, SmoothnessDampsNoiseAndSparsityDropsSmallWeights) {
  const int64_t T = 60, K = 6, V = 150;
  rig::Blendshapes shapes = synthetic_rig(V, K, {});
  // Two nearly equal targets: without smoothing, noise throws weight between them.
  for (size_t i = 0; i < shapes.deltas[1].size(); ++i) shapes.deltas[1][i] = shapes.deltas[0][i] * 1.001f + 1e-5f * float(i % 7);
  std::vector<float> truth(static_cast<size_t>(T * K), 0.f);
  for (int64_t t = 0; t < T; ++t) truth[static_cast<size_t>(t * K)] = 0.4f, truth[static_cast<size_t>(t * K + 2)] = 0.0002f;
  rig::SolveOptions rough;
  rough.smooth = 0;
  rough.sparsity = 0;
  const rig::Rig r0(shapes, rough), r1(shapes);  // r1: the defaults
  std::vector<float> frames = test::frames_of(r0, truth, T);
  std::mt19937 rng(5);
  std::normal_distribution<float> n(0.f, 2e-4f);
  for (float& v : frames) v += n(rng);
  auto jitter = [&](const rig::Solution& s) {
    double sum = 0;
    for (int64_t t = 1; t < T; ++t) sum += std::abs(s.frame(t)[1] - s.frame(t - 1)[1]);
    return sum / double(T - 1);
  };
  const rig::Solution s0 = r0.solve(frames.data(), T, V * 3), s1 = r1.solve(frames.data(), T, V * 3);
  EXPECT_LT(jitter(s1), 0.5 * jitter(s0));
  int dropped = 0;
  for (int64_t t = 0; t < T; ++t) dropped += s1.frame(t)[2] == 0.f;
  EXPECT_GT(dropped, T / 2);  // 0.0002 is below the default sparsity (0.0005)
}

TEST(Rig, RefusesBadFramesAndRigs) {
  const rig::Rig r(synthetic_rig(50, 4, {}));
  std::vector<float> frames(static_cast<size_t>(3 * 150), 0.f);
  try {
    r.solve(frames.data(), 3, 147, "anim.npy");
    FAIL() << "a width that is not the rig's was accepted";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("anim.npy"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("50 vertices"), std::string::npos) << e.what();
  }
  frames[200] = NAN;
  EXPECT_THROW(r.solve(frames.data(), 3, 150, "anim.npy"), FormatError);
  rig::Blendshapes none = synthetic_rig(50, 0, {});
  EXPECT_THROW(rig::Rig{none}, FormatError);
  EXPECT_THROW(rig::Rig(synthetic_rig(50, 3, {0, 1, 2})), FormatError);  // every target zero
}

TEST(RigArkit, MapsNameVariants) {
  const auto& names = rig::arkit_names();
  ASSERT_EQ(names.size(), 52u);
  auto name_of = [&](const std::string& n) {
    const int i = rig::arkit_index(n);
    return i < 0 ? std::string("-") : names[static_cast<size_t>(i)];
  };
  EXPECT_EQ(name_of("jawOpen"), "jawOpen");
  EXPECT_EQ(name_of("JawOpen"), "jawOpen");
  EXPECT_EQ(name_of("blendShape1.jawOpen"), "jawOpen");
  EXPECT_EQ(name_of("Face:jawOpen"), "jawOpen");
  EXPECT_EQ(name_of("head_jawOpen"), "jawOpen");
  EXPECT_EQ(name_of("eyeBlink_L"), "eyeBlinkLeft");
  EXPECT_EQ(name_of("eyeBlink_R"), "eyeBlinkRight");
  EXPECT_EQ(name_of("EyeBlinkLeft"), "eyeBlinkLeft");
  EXPECT_EQ(name_of("eyeBlinkR"), "eyeBlinkRight");
  EXPECT_EQ(name_of("eye_blink_left"), "eyeBlinkLeft");
  EXPECT_EQ(name_of("blendShape1.mouthSmile_L"), "mouthSmileLeft");
  EXPECT_EQ(name_of("MOUTHSMILE_R"), "mouthSmileRight");
  EXPECT_EQ(name_of("mouthLeft"), "mouthLeft");
  EXPECT_EQ(name_of("mouth_L"), "mouthLeft");
  EXPECT_EQ(name_of("mouthRollLower"), "mouthRollLower");  // a final lower-case r is no side
  EXPECT_EQ(name_of("browInnerUp"), "browInnerUp");
  EXPECT_EQ(name_of("smile"), "-");
  EXPECT_EQ(name_of("xjawopen"), "-");
  EXPECT_EQ(name_of("jawOpenWide"), "-");
  const rig::ArkitMapping m = rig::map_to_arkit({"jawOpen", "Basis", "JawOpen", "eyeBlink_L"});
  EXPECT_EQ(m.arkit, (std::vector<int>{17, -1, -1, 0}));
  EXPECT_EQ(m.unmapped, std::vector<std::string>{"Basis"});
  EXPECT_EQ(m.duplicates, std::vector<std::string>{"JawOpen"});
  EXPECT_EQ(m.missing.size(), 50u);
}

TEST(RigArkit, LiveLinkTimecode) {
  EXPECT_EQ(rig::live_link_timecode(0, 30), "00:00:00:00.000");
  EXPECT_EQ(rig::live_link_timecode(31, 30), "00:00:01:01.000");
  EXPECT_EQ(rig::live_link_timecode(30 * 3723 + 29, 30), "01:02:03:29.000");
  EXPECT_EQ(rig::live_link_timecode(1, 60), "00:00:00:01.000");
}

TEST(RigBlinks, SeededNaturalBlinksOnTheEyeBlinkTargets) {
  rig::Blendshapes shapes = synthetic_rig(30, 4, {});
  shapes.names = {"jawOpen", "eyeBlink_L", "EyeBlinkRight", "mouthSmile_L"};
  const rig::Rig r(shapes);
  const int64_t T = 30 * 60;  // one minute at 30 fps, face at rest
  std::vector<float> frames(static_cast<size_t>(T * 90));
  for (int64_t t = 0; t < T; ++t) std::copy(shapes.base.begin(), shapes.base.end(), frames.begin() + t * 90);
  const rig::Solution rest = r.solve(frames.data(), T, 90);
  rig::Solution a = rest, b = rest, c = rest;
  rig::BlinkOptions o;
  o.seed = 4;
  const int64_t n = rig::add_blinks(a, 30, o);
  EXPECT_GE(n, 8);   // 17 a minute on average
  EXPECT_LE(n, 30);
  rig::add_blinks(b, 30, o);
  EXPECT_EQ(a.weights, b.weights);  // seeded
  o.seed = 5;
  rig::add_blinks(c, 30, o);
  EXPECT_NE(a.weights, c.weights);
  int64_t segments = 0, moving = 0;
  float peak = 0;
  for (int64_t t = 0; t < T; ++t) {
    EXPECT_EQ(a.frame(t)[1], a.frame(t)[2]);  // both eyes together
    EXPECT_EQ(a.frame(t)[0], 0.f);            // other targets untouched
    EXPECT_EQ(a.frame(t)[3], 0.f);
    const float w = a.frame(t)[1];
    moving += w > 0.f;
    peak = std::max(peak, w);
    if (w == 0.f && peak > 0.f) {  // a blink ended: the eyes closed (nearly, between frames)
      EXPECT_GT(peak, 0.75f) << t;
      ++segments;
      peak = 0;
    }
  }
  EXPECT_EQ(segments, n);
  EXPECT_LE(moving, n * 13);  // at most 0.4 s (12 frames) each
  EXPECT_GE(moving, n * 5);   // at least 0.2 s
  rig::Solution none = rest;
  none.names = {"a", "b", "c", "d"};
  EXPECT_THROW(rig::add_blinks(none, 30), Error);
}

// The facecap rig (three.js's Face Cap example: 2,694-vertex head, 52 ARKit targets).
class FacecapRig : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string path = test::shared_path(kFacecap);
    if (!path.empty()) rig_ = new rig::Rig(rig::Rig::load(path));
  }
  static void TearDownTestSuite() {
    delete rig_;
    rig_ = nullptr;
  }
  static rig::Rig* rig_;
};
rig::Rig* FacecapRig::rig_ = nullptr;

TEST_F(FacecapRig, KnownWeightCurvesAreReproduced) {
  if (!rig_) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  const rig::Rig& r = *rig_;
  ASSERT_EQ(r.num_vertices(), 2694);
  ASSERT_EQ(r.num_targets(), 52);
  const int64_t T = 300, K = 52;
  const std::vector<float> truth = test::known_weight_curves(T, K);
  const std::vector<float> frames = test::frames_of(r, truth, T);
  const rig::Solution s = r.solve(frames.data(), T, r.num_vertices() * 3, "facecap frames");
  EXPECT_LT(s.report.residual_percent, 0.5);
  for (float w : s.weights) ASSERT_TRUE(w >= 0.f && w <= 1.f);
  const std::vector<std::string> separated = {"jawOpen",      "eyeBlink_L",   "eyeBlink_R",  "mouthSmile_L",
                                              "mouthSmile_R", "browInnerUp",  "cheekPuff",   "mouthPucker",
                                              "browDown_L",   "browDown_R",   "mouthFunnel", "noseSneer_L"};
  for (const std::string& name : separated) {
    const auto it = std::find(r.names().begin(), r.names().end(), name);
    ASSERT_NE(it, r.names().end()) << name;
    const auto k = static_cast<int64_t>(it - r.names().begin());
    double worst = 0;
    for (int64_t t = 0; t < T; ++t)
      worst = std::max(worst, double(std::abs(s.frame(t)[k] - truth[static_cast<size_t>(t * K + k)])));
    EXPECT_LT(worst, 0.05) << name;
  }
  for (const std::string& name : s.report.inactive)  // targets that move nothing stay at 0
    for (int64_t t = 0; t < T; ++t)
      ASSERT_EQ(s.frame(t)[std::find(r.names().begin(), r.names().end(), name) - r.names().begin()], 0.f);
}

TEST_F(FacecapRig, CsvHasLiveLinkColumnsAndEqualsTheJson) {
  if (!rig_) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  const rig::Rig& r = *rig_;
  const int64_t T = 20;
  const std::vector<float> frames = test::frames_of(r, test::known_weight_curves(T, 52), T);
  const rig::Solution s = r.solve(frames.data(), T, r.num_vertices() * 3);
  const nlohmann::json j = nlohmann::json::parse(rig::weights_json(s, 30));
  ASSERT_EQ(j["fps"].get<double>(), 30.0);
  ASSERT_EQ(j["names"].size(), 52u);
  ASSERT_EQ(j["weights"].size(), static_cast<size_t>(T));
  EXPECT_EQ(j["arkit"]["jawOpen"], "jawOpen");
  EXPECT_EQ(j["arkit"]["eyeBlink_L"], "eyeBlinkLeft");
  EXPECT_EQ(j["arkit"].size(), 52u);  // every facecap name is an ARKit name
  EXPECT_TRUE(j["unmapped"].empty());

  std::istringstream csv(rig::live_link_csv(s, 30));
  std::string line;
  std::getline(csv, line);
  // Live Link Face's header, as the app writes it.
  EXPECT_EQ(line,
            "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
            "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
            "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
            "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
            "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
            "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
            "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
            "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
            "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll");
  std::vector<std::string> header;
  {
    std::istringstream h(line);
    for (std::string c; std::getline(h, c, ',');) header.push_back(c);
  }
  ASSERT_EQ(header.size(), 63u);
  int64_t rows = 0;
  while (std::getline(csv, line)) {
    std::vector<std::string> cells;
    std::istringstream l(line);
    for (std::string c; std::getline(l, c, ',');) cells.push_back(c);
    ASSERT_EQ(cells.size(), header.size());
    EXPECT_EQ(cells[1], "61");
    for (size_t k = 0; k < 52; ++k) {
      const std::string& rig_name = j["names"][k];
      std::string column = j["arkit"][rig_name];
      column[0] = static_cast<char>(std::toupper(column[0]));
      const size_t c = static_cast<size_t>(std::find(header.begin(), header.end(), column) - header.begin());
      ASSERT_LT(c, header.size()) << column;
      EXPECT_EQ(std::stod(cells[c]), j["weights"][rows][k].get<double>()) << rows << " " << column;
    }
    for (size_t c = 54; c < 63; ++c) EXPECT_EQ(std::stod(cells[c]), 0.0);
    ++rows;
  }
  EXPECT_EQ(rows, T);
}

}  // namespace
}  // namespace codetalker
