// The public C++ API (codetalker.h) against the original's outputs in ../shared/golden,
// and its promises: one loaded model shared by threads and streams gives the same frames
// as one caller; progress can cancel; errors name what is wrong.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "codetalker/codetalker.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "golden_cases.h"
#include "test_support.h"

using namespace codetalker;

namespace {

struct Golden {
  std::string dir, ck;
  AnimatorOptions opts;
  std::string condition;
  std::vector<float> speech, tmpl, gold;
  int64_t frames = 0;
};

// Loads a golden case's inputs; false (after CT_SHARED_ABSENT) when shared/ is missing.
bool load_golden(const test::GoldenCase& c, Golden* g, EngineMode mode = EngineMode::Exact) {
  g->dir = test::shared_path(std::string("golden/") + c.golden);
  g->ck = test::shared_path(std::string("golden/") + c.ckpt);
  if (g->dir.empty() || g->ck.empty()) return false;
  g->opts.config = g->ck + "/config/" + c.dataset + "/stage2.yaml";
  g->opts.checkpoint = g->ck + "/" + c.stage2;
  g->opts.vqvae = g->ck + "/" + c.stage1;
  g->opts.wav2vec2 = g->ck + "/facebook/wav2vec2-base-960h";
  g->opts.mode = mode;
  g->condition = test::read_json(g->dir + "/manifest.json")["condition"].get<std::string>();
  g->speech = io::read_npy(g->dir + "/input/audio_raw.npy").to_floats();
  g->tmpl = io::read_npy(g->dir + "/input/template.npy").to_floats();
  auto gold = io::read_npy(g->dir + "/stage2_predict/vertices.npy");
  g->frames = gold.shape[0];
  g->gold = gold.to_floats();
  return true;
}

double max_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

// max |gold − template| over the clip: the scale of the tolerances (as the parity tests).
double motion_scale(const Golden& g) {
  double m = 0;
  const size_t V = g.tmpl.size();
  for (size_t i = 0; i < g.gold.size(); ++i) m = std::max(m, std::abs(double(g.gold[i]) - g.tmpl[i % V]));
  return m;
}

class PublicApiGolden : public ::testing::TestWithParam<test::GoldenCase> {};

TEST_P(PublicApiGolden, AnimateMatchesTheOriginalsPrediction) {
  Golden g;
  if (!load_golden(GetParam(), &g)) CT_SHARED_ABSENT << "shared/golden absent: " << GetParam().golden;
  Animator model(g.opts);
  Animation a = model.animate(g.speech.data(), g.speech.size(), g.tmpl.data(), g.tmpl.size(), {g.condition});
  ASSERT_EQ(a.frames, g.frames);
  ASSERT_EQ(a.vertex_dim, static_cast<int64_t>(g.tmpl.size()));
  EXPECT_EQ(a.fps, std::string(GetParam().dataset) == "BIWI" ? 25.0 : 30.0);
  EXPECT_LE(max_diff(a.vertices, g.gold), 1e-4 * motion_scale(g));
  // The clip's file through load_audio gives the same animation.
  Animation f = model.animate_file(g.dir + "/input/speech.wav", g.tmpl, {g.condition});
  EXPECT_EQ(f.vertices, a.vertices);
}

TEST_P(PublicApiGolden, TwoThreadsOnOneModelGiveTheFramesOfOne) {
  Golden g;
  if (!load_golden(GetParam(), &g)) CT_SHARED_ABSENT << "shared/golden absent: " << GetParam().golden;
  const Animator model(g.opts);
  const std::string other = model.conditions().front() == g.condition ? model.conditions().back()
                                                                       : model.conditions().front();
  const StyleChoice styles[2] = {{g.condition}, {other, g.condition, 0.25}};
  Animation one[2], two[2];
  for (int k = 0; k < 2; ++k) one[k] = model.animate(g.speech, g.tmpl, styles[k]);
  // Two threads, each running its clips twice, on the one model at once.
  std::vector<std::thread> threads;
  for (int k = 0; k < 2; ++k)
    threads.emplace_back([&, k] {
      for (int rep = 0; rep < 2; ++rep) two[k] = model.animate(g.speech, g.tmpl, styles[k]);
    });
  for (auto& t : threads) t.join();
  for (int k = 0; k < 2; ++k) EXPECT_EQ(two[k].vertices, one[k].vertices) << "style " << k;
  EXPECT_NE(one[0].vertices, one[1].vertices);  // the styles differ, so the check has teeth
}

TEST_P(PublicApiGolden, StreamsInParallelAndInAnyPiecesGiveTheSameFrames) {
  Golden g;
  if (!load_golden(GetParam(), &g)) CT_SHARED_ABSENT << "shared/golden absent: " << GetParam().golden;
  const Animator model(g.opts);
  auto run = [&](size_t piece) {
    Stream s = model.stream(g.tmpl.data(), g.tmpl.size(), {g.condition});
    std::vector<float> frames;
    for (size_t i = 0; i < g.speech.size(); i += piece) {
      const size_t n = std::min(piece, g.speech.size() - i);
      auto f = s.push(g.speech.data() + i, n);
      frames.insert(frames.end(), f.begin(), f.end());
    }
    auto f = s.finish();
    frames.insert(frames.end(), f.begin(), f.end());
    EXPECT_EQ(s.frames_emitted() * s.vertex_dim(), static_cast<int64_t>(frames.size()));
    EXPECT_THROW(s.push(g.speech.data(), 1), Error);
    return frames;
  };
  const std::vector<float> ref = run(320);
  EXPECT_EQ(static_cast<int64_t>(ref.size()), g.frames * static_cast<int64_t>(g.tmpl.size()));
  std::vector<float> odd, big;
  std::thread a([&] { odd = run(17); });
  std::thread b([&] { big = run(4000); });
  a.join();
  b.join();
  EXPECT_EQ(odd, ref);
  EXPECT_EQ(big, ref);
  // A stream stays usable after its Animator is gone (it keeps the model).
  std::vector<float> late;
  {
    Stream s = Animator(g.opts).stream(g.tmpl.data(), g.tmpl.size(), {g.condition});
    late = s.push(g.speech.data(), g.speech.size());
    auto f = s.finish();
    late.insert(late.end(), f.begin(), f.end());
  }
  EXPECT_EQ(late, ref);
}

INSTANTIATE_TEST_SUITE_P(Golden, PublicApiGolden, ::testing::ValuesIn(test::kGoldenCases), test::golden_case_name);

class PublicApi : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!load_golden(test::kGoldenCases[0], &g_)) CT_SHARED_ABSENT << "shared/golden absent";
  }
  Golden g_;
};

TEST_F(PublicApi, ProgressCountsFramesAndCanCancel) {
  const Animator model(g_.opts);
  std::vector<int64_t> seen;
  model.animate(g_.speech, g_.tmpl, {g_.condition}, [&](int64_t done, int64_t total) {
    EXPECT_EQ(total, g_.frames);
    seen.push_back(done);
    return true;
  });
  ASSERT_EQ(static_cast<int64_t>(seen.size()), g_.frames);
  for (size_t i = 0; i < seen.size(); ++i) EXPECT_EQ(seen[i], static_cast<int64_t>(i + 1));
  int64_t calls = 0;
  EXPECT_THROW(model.animate(g_.speech, g_.tmpl, {g_.condition}, [&](int64_t done, int64_t) {
    ++calls;
    return done < 3;
  }),
               Cancelled);
  EXPECT_EQ(calls, 3);  // stopped at the third frame
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST_F(PublicApi, ErrorsSayWhatIsWrong) {
  const Animator model(g_.opts);
  std::vector<float> small(g_.tmpl.begin(), g_.tmpl.end() - 3);
  EXPECT_NE(error_of([&] { model.animate(g_.speech, small, {g_.condition}); }).find("the model expects 100 vertices"),
            std::string::npos);
  const std::string unknown = error_of([&] { model.animate(g_.speech, g_.tmpl, {"nobody"}); });
  EXPECT_NE(unknown.find("'nobody'"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find(model.conditions().front()), std::string::npos) << unknown;  // lists the valid ones
  EXPECT_NE(error_of([&] { model.animate(g_.speech, g_.tmpl, {g_.condition, g_.condition, 1.5}); }).find("outside [0, 1]"),
            std::string::npos);
  const int64_t need = model.min_samples();
  ASSERT_GT(need, 1);
  std::vector<float> shorter(g_.speech.begin(), g_.speech.begin() + need - 1);
  EXPECT_NE(error_of([&] { model.animate(shorter, g_.tmpl, {g_.condition}); }).find("audio too short"), std::string::npos);
  std::vector<float> enough(g_.speech.begin(), g_.speech.begin() + need);
  EXPECT_EQ(model.animate(enough, g_.tmpl, {g_.condition}).frames, 1);
  EXPECT_NE(error_of([&] { model.stream(small.data(), small.size(), {g_.condition}); }).find("100 vertices"),
            std::string::npos);
  StreamSettings exact;
  exact.mode = EngineMode::Exact;
  EXPECT_NE(error_of([&] { model.stream(g_.tmpl.data(), g_.tmpl.size(), {g_.condition}, exact); }).find("cannot stream"),
            std::string::npos);
  AnimatorOptions bad = g_.opts;
  bad.checkpoint = g_.ck + "/no-such.pth.tar";
  EXPECT_NE(error_of([&] { Animator m(bad); }).find("no-such.pth.tar"), std::string::npos);
  AnimatorOptions typo = g_.opts;
  typo.wav2vec2 = g_.ck + "/facebook/wav2vec2-typo";
  const std::string w = error_of([&] { Animator m(typo); });
  EXPECT_NE(w.find("wav2vec2-typo: wav2vec2 folder not found"), std::string::npos) << w;
  EXPECT_THROW(parse_engine_mode("fast"), Error);
  EXPECT_EQ(parse_engine_mode(engine_mode_name(EngineMode::Cached)), EngineMode::Cached);
}

TEST(PublicApiFiles, LoadFaceReadsArraysMeshesAndPickles) {
  const std::string dir = test::temp_dir("api-face");
  const std::vector<float> v = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
  io::write_npy(dir + "/t.npy", io::Array::from_floats(v, {4, 3}));
  EXPECT_EQ(load_face(dir + "/t.npy").vertices, v);
  EXPECT_TRUE(load_face(dir + "/t.npy").faces.empty());
  io::write_npy(dir + "/bad.npy", io::Array::from_floats(std::vector<float>(8, 0.f), {2, 4}));
  EXPECT_NE(error_of([&] { load_face(dir + "/bad.npy"); }).find("(V, 3)"), std::string::npos);
  io::Mesh m;
  m.vertices = v;
  m.faces = {0, 1, 2, 0, 2, 3};
  io::write_obj_vertices(dir + "/t.obj", m.vertices.data(), 4, m.faces);
  Face f = load_face(dir + "/t.obj");
  EXPECT_EQ(f.vertices, v);
  EXPECT_EQ(f.faces, m.faces);
  CT_REQUIRE_SHARED(pkl, "data/fixtures/templates_small_p4.pkl");
  EXPECT_EQ(load_face(pkl, "M1").vertices.size(), 150u);  // (50, 3)
  const std::string missing = error_of([&] { load_face(pkl, "nobody"); });
  EXPECT_NE(missing.find("no subject 'nobody'"), std::string::npos) << missing;
  EXPECT_NE(error_of([&] { load_face(pkl); }).find("needs a subject"), std::string::npos);
}

}  // namespace
