// The C API's retargets and rigs (ct_retarget_*, ct_rig_*) through libcodetalker.so against
// the C++ classes they wrap (linked statically here, for the reference numbers): the facecap
// rig's known weight curves recovered, streaming = whole clip, a FIT applied as the C++
// Retarget applies it, and bad input refused with the status and the file named.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>

#include "../rig/rig_curves.h"
#include "character_fixtures.h"
#include "codetalker/codetalker_c.h"
#include "codetalker/io/mesh.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "test_support.h"

using namespace codetalker;

namespace {

const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

bool has(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// 100 |pose(w) - frames| / |frames - base|, from the C++ rig's pose of each frame's weights.
double residual_percent(const rig::Rig& r, const std::vector<float>& frames, const float* weights, int64_t T) {
  const int64_t W = r.num_vertices() * 3, K = r.num_targets();
  const std::vector<float>& base = r.shapes().base;
  double rest = 0, motion = 0;
  for (int64_t t = 0; t < T; ++t) {
    const std::vector<float> p = r.pose(weights + t * K);
    for (int64_t i = 0; i < W; ++i) {
      const double x = frames[static_cast<size_t>(t * W + i)];
      rest += (p[static_cast<size_t>(i)] - x) * (p[static_cast<size_t>(i)] - x);
      motion += (x - base[static_cast<size_t>(i)]) * (x - base[static_cast<size_t>(i)]);
    }
  }
  return 100 * std::sqrt(rest / motion);
}

class CApiRig : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    path_ = test::shared_path(kFacecap);
    if (path_.empty()) return;
    cpp_ = new rig::Rig(rig::Rig::load(path_));
    ASSERT_EQ(ct_rig_open(path_.c_str(), nullptr, &rig_), CT_OK) << ct_last_error();
  }
  static void TearDownTestSuite() {
    ct_rig_destroy(rig_);
    rig_ = nullptr;
    delete cpp_;
    cpp_ = nullptr;
  }
  void SetUp() override {
    if (path_.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  }
  static std::string path_;
  static rig::Rig* cpp_;
  static ct_rig* rig_;
};
std::string CApiRig::path_;
rig::Rig* CApiRig::cpp_ = nullptr;
ct_rig* CApiRig::rig_ = nullptr;

TEST_F(CApiRig, SizesNamesAndArkitNames) {
  ASSERT_EQ(ct_rig_vertex_dim(rig_), 2694 * 3);
  ASSERT_EQ(ct_rig_target_count(rig_), 52);
  const char* const* names = ct_rig_names(rig_);
  const char* const* arkit = ct_rig_arkit_names(rig_);
  for (int64_t k = 0; k < 52; ++k) {
    ASSERT_NE(names[k], nullptr);
    EXPECT_EQ(names[k], cpp_->names()[static_cast<size_t>(k)]);
    ASSERT_NE(arkit[k], nullptr);
    EXPECT_STRNE(arkit[k], "") << names[k];  // facecap's 52 are ARKit's 52
    for (const auto& [rig_name, arkit_name] : {std::pair<std::string, std::string>{"jawOpen", "jawOpen"},
                                               {"eyeBlink_L", "eyeBlinkLeft"},
                                               {"mouthSmile_R", "mouthSmileRight"}}) {
      if (names[k] == rig_name) {
        EXPECT_EQ(arkit[k], arkit_name);
      }
    }
  }
  EXPECT_EQ(names[52], nullptr);
  EXPECT_EQ(arkit[52], nullptr);
  EXPECT_EQ(ct_rig_names(nullptr), nullptr);
  EXPECT_TRUE(has(ct_last_error(), "ct_rig_names: NULL handle"));
  EXPECT_EQ(ct_rig_target_count(nullptr), 0);
}

TEST_F(CApiRig, KnownWeightCurvesRecoveredWholeClipAndStreamed) {
  const int64_t T = 300, K = 52, W = ct_rig_vertex_dim(rig_);
  const std::vector<float> truth = test::known_weight_curves(T, K);
  const std::vector<float> frames = test::frames_of(*cpp_, truth, T);
  ct_weights w;
  ASSERT_EQ(ct_rig_solve(rig_, frames.data(), T, W, &w), CT_OK) << ct_last_error();
  ASSERT_EQ(w.frames, T);
  ASSERT_EQ(w.targets, K);
  EXPECT_LT(residual_percent(*cpp_, frames, w.weights, T), 0.5);
  EXPECT_LT(w.residual_percent, 0.5);
  EXPECT_NEAR(w.residual_percent, residual_percent(*cpp_, frames, w.weights, T), 1e-3);
  for (int64_t i = 0; i < T * K; ++i) ASSERT_TRUE(w.weights[i] >= 0.f && w.weights[i] <= 1.f) << i;
  const char* const* names = ct_rig_names(rig_);
  for (const std::string name : {"jawOpen", "eyeBlink_L", "eyeBlink_R", "mouthSmile_L", "mouthSmile_R", "browInnerUp"}) {
    const int64_t k = std::find_if(names, names + K, [&](const char* n) { return name == n; }) - names;
    ASSERT_LT(k, K) << name;
    double worst = 0;
    for (int64_t t = 0; t < T; ++t)
      worst = std::max(worst, double(std::abs(w.weights[t * K + k] - truth[static_cast<size_t>(t * K + k)])));
    EXPECT_LT(worst, 0.05) << name;
  }
  // The C++ solve's numbers exactly.
  const rig::Solution cpp = cpp_->solve(frames.data(), T, W);
  ASSERT_TRUE(std::equal(cpp.weights.begin(), cpp.weights.end(), w.weights));

  // Streaming: frame by frame the whole clip's weights, twice (reset starts over), to 1e-3
  // (float rounding of the batch's matrix products against per-frame ones: ~1e-4 here).
  std::vector<float> one(static_cast<size_t>(K));
  for (int pass = 0; pass < 2; ++pass) {
    double worst = 0;
    for (int64_t t = 0; t < T; ++t) {
      ASSERT_EQ(ct_rig_solve_next(rig_, frames.data() + t * W, static_cast<size_t>(W), one.data(), one.size()), CT_OK)
          << ct_last_error();
      for (int64_t k = 0; k < K; ++k) worst = std::max(worst, double(std::abs(one[static_cast<size_t>(k)] - w.weights[t * K + k])));
    }
    EXPECT_LT(worst, 1e-3) << "pass " << pass;
    ct_rig_reset(rig_);
  }
  ct_weights_free(&w);
  EXPECT_EQ(w.weights, nullptr);
  EXPECT_EQ(w.frames, 0);
}

TEST_F(CApiRig, BadFramesAreArgumentsNamingTheRigFile) {
  const int64_t T = 3, K = 52, W = ct_rig_vertex_dim(rig_);
  std::vector<float> frames = test::frames_of(*cpp_, test::known_weight_curves(T, K), T);
  ct_weights w;
  EXPECT_EQ(ct_rig_solve(rig_, frames.data(), 1, W - 3, &w), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), path_) && has(ct_last_error(), "2694 vertices")) << ct_last_error();
  EXPECT_EQ(w.weights, nullptr);
  EXPECT_EQ(ct_rig_solve(rig_, frames.data(), 0, W, &w), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(ct_rig_solve(rig_, nullptr, 1, W, &w), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), "ct_rig_solve: frames is NULL")) << ct_last_error();
  frames[static_cast<size_t>(W + 7)] = NAN;
  EXPECT_EQ(ct_rig_solve(rig_, frames.data(), T, W, &w), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), path_) && has(ct_last_error(), "frame 1 has a NaN")) << ct_last_error();

  // Streaming: wrong lengths and a NaN frame are refused and leave the stream where it was.
  std::vector<float> a(static_cast<size_t>(K), -1.f), b(static_cast<size_t>(K));
  EXPECT_EQ(ct_rig_solve_next(rig_, frames.data(), static_cast<size_t>(W - 1), a.data(), a.size()), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), path_)) << ct_last_error();
  EXPECT_EQ(ct_rig_solve_next(rig_, frames.data(), static_cast<size_t>(W), a.data(), a.size() - 1), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(ct_rig_solve_next(rig_, frames.data() + W, static_cast<size_t>(W), a.data(), a.size()), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), path_) && has(ct_last_error(), "NaN")) << ct_last_error();
  EXPECT_EQ(a[0], -1.f);  // untouched
  ASSERT_EQ(ct_rig_solve_next(rig_, frames.data(), static_cast<size_t>(W), a.data(), a.size()), CT_OK);
  ct_rig_reset(rig_);
  ASSERT_EQ(ct_rig_solve_next(rig_, frames.data(), static_cast<size_t>(W), b.data(), b.size()), CT_OK);
  EXPECT_EQ(a, b);  // the failed calls did not advance the stream: both are a first frame
  ct_rig_reset(rig_);
}

TEST(CApiRigFiles, MissingCorruptAndTargetlessRigsAndBadOptions) {
  const std::string dir = test::temp_dir("capi_rig");
  ct_rig* r = reinterpret_cast<ct_rig*>(1);
  EXPECT_EQ(ct_rig_open((dir + "/missing.glb").c_str(), nullptr, &r), CT_ERROR_FILE);
  EXPECT_EQ(r, nullptr);
  EXPECT_TRUE(has(ct_last_error(), dir + "/missing.glb")) << ct_last_error();
  std::ofstream(dir + "/corrupt.glb") << "glTF this is no binary glTF";
  EXPECT_EQ(ct_rig_open((dir + "/corrupt.glb").c_str(), nullptr, &r), CT_ERROR_FORMAT);
  EXPECT_TRUE(has(ct_last_error(), dir + "/corrupt.glb")) << ct_last_error();
  const std::string face = test::source_dir() + "/models/synth_face.ply";  // a mesh without morph targets
  EXPECT_EQ(ct_rig_open(face.c_str(), nullptr, &r), CT_ERROR_FORMAT);
  EXPECT_TRUE(has(ct_last_error(), face) && has(ct_last_error(), "no morph targets")) << ct_last_error();
  EXPECT_EQ(ct_rig_open(nullptr, nullptr, &r), CT_ERROR_INVALID_ARGUMENT);

  CT_REQUIRE_SHARED(facecap, kFacecap);
  ct_rig_options o;
  ct_rig_options_init(&o);
  EXPECT_EQ(o.smooth, rig::SolveOptions{}.smooth);
  EXPECT_EQ(o.sparsity, rig::SolveOptions{}.sparsity);
  o.smooth = -1;
  EXPECT_EQ(ct_rig_open(facecap.c_str(), &o, &r), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), "smoothness")) << ct_last_error();
  ct_rig_options_init(&o);
  o.mesh = "no such mesh";
  EXPECT_EQ(ct_rig_open(facecap.c_str(), &o, &r), CT_ERROR_FORMAT);
  EXPECT_TRUE(has(ct_last_error(), facecap)) << ct_last_error();
  o.mesh = "head";  // by name, as the default picks it
  ASSERT_EQ(ct_rig_open(facecap.c_str(), &o, &r), CT_OK) << ct_last_error();
  EXPECT_EQ(ct_rig_target_count(r), 52);
  ct_rig_destroy(r);
}

// ---------------------------------------------------------------- retargets

class CApiRetarget : public ::testing::Test {
 protected:
  void SetUp() override {
    source_ = io::read_mesh(test::source_dir() + "/models/synth_face.ply");
    dir_ = test::temp_dir("capi_retarget");
    fit_path_ = dir_ + "/small.fit";
    retarget::write_fit(fit_path_, test::small_fit(source_, "synth_face.ply"));
    ASSERT_EQ(ct_retarget_open(fit_path_.c_str(), &r_), CT_OK) << ct_last_error();
  }
  void TearDown() override { ct_retarget_destroy(r_); }
  io::Mesh source_;
  std::string dir_, fit_path_;
  ct_retarget* r_ = nullptr;
};

TEST_F(CApiRetarget, AppliesAsTheCppRetargetWholeClipAndFrameByFrame) {
  const retarget::Retarget cpp(fit_path_);
  const int64_t T = 12, ws = ct_retarget_source_dim(r_), wt = ct_retarget_target_dim(r_);
  ASSERT_EQ(ws, 4036 * 3);
  ASSERT_EQ(wt, 3 * cpp.target_vertices());
  ASSERT_GT(wt, 3000);
  const std::vector<float> clip = test::source_clip(source_, T);
  const std::vector<float> want = cpp.apply(clip.data(), T, ws);
  ct_animation a;
  ASSERT_EQ(ct_retarget_apply(r_, clip.data(), T, ws, &a), CT_OK) << ct_last_error();
  ASSERT_EQ(a.frames, T);
  ASSERT_EQ(a.vertex_dim, wt);
  EXPECT_EQ(a.fps, 0);
  EXPECT_TRUE(std::equal(want.begin(), want.end(), a.vertices));
  // The motion is there (not the rest pose): the first target vertex moves by scale x source motion.
  double moved = 0;
  for (int64_t i = 0; i < wt; ++i) moved = std::max(moved, double(std::abs(a.vertices[wt + i] - a.vertices[i])));
  EXPECT_GT(moved, 0.01);
  std::vector<float> frame(static_cast<size_t>(wt));
  for (int64_t t = 0; t < T; ++t) {
    ASSERT_EQ(ct_retarget_apply_frame(r_, clip.data() + t * ws, static_cast<size_t>(ws), frame.data(), frame.size()),
              CT_OK)
        << ct_last_error();
    ASSERT_TRUE(std::equal(frame.begin(), frame.end(), a.vertices + t * wt)) << t;
  }
  ct_animation_free(&a);

  ct_face face;
  ASSERT_EQ(ct_retarget_target_face(r_, &face), CT_OK);
  EXPECT_EQ(std::vector<float>(face.vertices, face.vertices + face.vertices_len), cpp.fit().target_rest);
  EXPECT_EQ(std::vector<int32_t>(face.triangles, face.triangles + face.triangles_len), cpp.fit().target_triangles);
  ct_face_free(&face);
}

TEST_F(CApiRetarget, BadFramesAndFilesAreRefusedNamingTheFile) {
  const int64_t ws = ct_retarget_source_dim(r_), wt = ct_retarget_target_dim(r_);
  std::vector<float> clip = test::source_clip(source_, 2);
  ct_animation a;
  EXPECT_EQ(ct_retarget_apply(r_, clip.data(), 1, ws - 3, &a), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), fit_path_) && has(ct_last_error(), "4036 vertices")) << ct_last_error();
  EXPECT_EQ(a.vertices, nullptr);
  EXPECT_EQ(ct_retarget_apply(r_, clip.data(), 0, ws, &a), CT_ERROR_INVALID_ARGUMENT);
  clip[static_cast<size_t>(ws + 5)] = NAN;
  EXPECT_EQ(ct_retarget_apply(r_, clip.data(), 2, ws, &a), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), fit_path_) && has(ct_last_error(), "frame 1 has a NaN")) << ct_last_error();
  std::vector<float> frame(static_cast<size_t>(wt), 7.f);
  EXPECT_EQ(ct_retarget_apply_frame(r_, clip.data() + ws, static_cast<size_t>(ws), frame.data(), frame.size()),
            CT_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(frame[0], 7.f);  // untouched
  EXPECT_EQ(ct_retarget_apply_frame(r_, clip.data(), static_cast<size_t>(ws), frame.data(), frame.size() - 3),
            CT_ERROR_INVALID_ARGUMENT);
  EXPECT_TRUE(has(ct_last_error(), fit_path_)) << ct_last_error();
  EXPECT_EQ(ct_retarget_apply_frame(r_, clip.data(), static_cast<size_t>(ws + 3), frame.data(), frame.size()),
            CT_ERROR_INVALID_ARGUMENT);

  ct_retarget* r = reinterpret_cast<ct_retarget*>(1);
  EXPECT_EQ(ct_retarget_open((dir_ + "/missing.fit").c_str(), &r), CT_ERROR_FILE);
  EXPECT_EQ(r, nullptr);
  EXPECT_TRUE(has(ct_last_error(), dir_ + "/missing.fit")) << ct_last_error();
  std::ofstream(dir_ + "/bad.fit") << R"({"format": "something else"})";
  EXPECT_EQ(ct_retarget_open((dir_ + "/bad.fit").c_str(), &r), CT_ERROR_FORMAT);
  EXPECT_TRUE(has(ct_last_error(), dir_ + "/bad.fit") && has(ct_last_error(), "not a FIT")) << ct_last_error();
  EXPECT_EQ(ct_retarget_open(nullptr, &r), CT_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(ct_retarget_source_dim(nullptr), 0);
}

}  // namespace
