// The C API (codetalker_c.h, libcodetalker.so) against the original's outputs and the
// C++ API: the C example writes what `codetalker predict` writes and matches the golden
// predictions; ct_animate and ct_stream give the frames of Animator and Stream exactly.
// Linked to the shared library only (its C++ symbols included), not to the static ones.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>

#include "codetalker/codetalker.h"
#include "codetalker/codetalker_c.h"
#include "codetalker/io/npy.h"
#include "golden_list.h"
#include "test_support.h"

using namespace codetalker;

namespace {

std::string example_path() { return test::binary_dir() + "/examples/ct_animate_c"; }

std::string q(const std::string& s) { return "'" + s + "'"; }

std::vector<char> bytes_of(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

double max_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

// max |gold − template|: the scale of the parity tolerance (as the C++ parity tests).
double motion_scale(const std::vector<float>& gold, const std::vector<float>& tmpl) {
  double m = 0;
  for (size_t i = 0; i < gold.size(); ++i) m = std::max(m, std::abs(double(gold[i]) - tmpl[i % tmpl.size()]));
  return m;
}

// The example on a golden case's clip and template; its exit status, output in *out.
int run_example(const test::GoldenFiles& f, const std::string& npy, const std::string& style_args, std::string* out) {
  return test::run_command(example_path() + " " + q(f.config) + " " + q(f.stage2) + " " + q(f.stage1) + " " +
                               q(f.wav2vec2) + " " + q(f.dir + "/input/speech.wav") + " " +
                               q(f.dir + "/input/template.npy") + " " + q(npy) + " " + style_args,
                           out);
}

class CApiGolden : public ::testing::TestWithParam<test::GoldenCase> {
 protected:
  void SetUp() override {
    if (!test::golden_files(GetParam(), &f_)) CT_SHARED_ABSENT << "shared/golden absent: " << GetParam().golden;
    condition_ = test::read_json(f_.dir + "/manifest.json")["condition"].get<std::string>();
    tmpl_ = io::read_npy(f_.dir + "/input/template.npy").to_floats();
    work_ = test::temp_dir(std::string("capi-") + test::golden_case_name({GetParam(), 0}));
  }
  int run_example(const std::string& npy, const std::string& style_args, std::string* out) const {
    return ::run_example(f_, npy, style_args, out);
  }
  int run_predict(const std::string& npy, const std::string& style_flags, std::string* out) const {
    return test::run_command(test::cli_path() + " -q predict --config " + q(f_.config) + " --checkpoint " +
                                 q(f_.stage2) + " --vqvae " + q(f_.stage1) + " --wav2vec2 " + q(f_.wav2vec2) +
                                 " --wav " + q(f_.dir + "/input/speech.wav") + " --template " +
                                 q(f_.dir + "/input/template.npy") + " --out " + q(npy) + " " + style_flags,
                             out);
  }
  // The example's file against a golden prediction (parity tolerance) and predict's file (bytes).
  void expect_matches(const std::string& c_npy, const std::string& gold_npy, const std::string& cli_npy) const {
    io::Array c = io::read_npy(c_npy), gold = io::read_npy(gold_npy);
    ASSERT_EQ(c.shape, gold.shape) << c_npy;
    const std::vector<float> g = gold.to_floats();
    const double scale = motion_scale(g, tmpl_);
    EXPECT_GT(scale, 0);
    EXPECT_LE(max_diff(c.to_floats(), g), 1e-4 * scale) << c_npy << " vs " << gold_npy << ", scale " << scale;
    const std::vector<char> cb = bytes_of(c_npy), pb = bytes_of(cli_npy);
    ASSERT_FALSE(cb.empty());
    EXPECT_TRUE(cb == pb) << c_npy << " and " << cli_npy << " differ (" << cb.size() << " vs " << pb.size()
                          << " bytes)";
  }
  test::GoldenFiles f_;
  std::string condition_, work_;
  std::vector<float> tmpl_;
};

TEST_P(CApiGolden, ExampleWritesThePredictionOfTheOriginalAndOfTheCli) {
  std::string out;
  ASSERT_EQ(run_example(work_ + "/c.npy", q(condition_), &out), 0) << out;
  EXPECT_NE(out.find("wrote"), std::string::npos) << out;
  ASSERT_EQ(run_predict(work_ + "/cli.npy", "--condition " + q(condition_), &out), 0) << out;
  expect_matches(work_ + "/c.npy", f_.dir + "/stage2_predict/vertices.npy", work_ + "/cli.npy");
}

TEST_P(CApiGolden, ExampleInterpolatesStylesAsTheOriginal) {
  const auto sj = test::read_json(f_.dir + "/stage2_style/style.json");
  const std::string c1 = sj["condition"], c2 = sj["condition2"];
  const std::string w = std::to_string(sj["style_weight"].get<double>());
  std::string out;
  ASSERT_EQ(run_example(work_ + "/c.npy", q(c1) + " " + q(c2) + " " + w, &out), 0) << out;
  ASSERT_EQ(run_predict(work_ + "/cli.npy", "--condition " + q(c1) + " --condition2 " + q(c2) + " --style-weight " + w,
                        &out),
            0)
      << out;
  expect_matches(work_ + "/c.npy", f_.dir + "/stage2_style/vertices.npy", work_ + "/cli.npy");
}

TEST(CApiExample, FailsWithTheMessageAndNoFile) {
  test::GoldenFiles f;
  if (!test::golden_files(test::kGoldenCases[0], &f)) CT_SHARED_ABSENT << "shared/golden absent";
  const std::string work = test::temp_dir("capi-example-fails");
  std::string out;
  EXPECT_NE(run_example(f, work + "/bad.npy", "nobody", &out), 0);
  EXPECT_NE(out.find("'nobody'"), std::string::npos) << out;  // ct_last_error's message
  EXPECT_FALSE(std::ifstream(work + "/bad.npy").good());
  EXPECT_NE(run_example(f, work + "/bad.npy", "nobody nobody2 0.5x", &out), 0);
  EXPECT_NE(out.find("WEIGHT"), std::string::npos) << out;
  EXPECT_NE(test::run_command(example_path() + " too few", &out), 0);
  EXPECT_NE(out.find("usage:"), std::string::npos) << out;
}

// C API and C++ API, in one process: the same frames, offline and streaming.
TEST_P(CApiGolden, CApiGivesTheFramesOfTheCppApi) {
  ct_model_options o;
  ct_model_options_init(&o);
  o.config = f_.config.c_str();
  o.checkpoint = f_.stage2.c_str();
  o.vqvae = f_.stage1.c_str();
  o.wav2vec2 = f_.wav2vec2.c_str();
  ct_model* m = nullptr;
  ASSERT_EQ(ct_model_create(&o, &m), CT_OK) << ct_last_error();
  AnimatorOptions ao;
  ao.config = f_.config;
  ao.checkpoint = f_.stage2;
  ao.vqvae = f_.stage1;
  ao.wav2vec2 = f_.wav2vec2;
  const Animator cpp(ao);
  const std::vector<float> speech = io::read_npy(f_.dir + "/input/audio_raw.npy").to_floats();
  const int64_t gold_frames = io::read_npy(f_.dir + "/stage2_predict/vertices.npy").shape[0];

  ASSERT_EQ(ct_model_vertex_dim(m), static_cast<int64_t>(tmpl_.size()));
  EXPECT_EQ(ct_model_fps(m), cpp.fps());
  EXPECT_EQ(ct_model_min_samples(m), cpp.min_samples());
  EXPECT_EQ(std::string(ct_model_dataset(m)), cpp.dataset());
  ASSERT_EQ(ct_model_condition_count(m), cpp.conditions().size());
  for (size_t i = 0; i < cpp.conditions().size(); ++i) EXPECT_EQ(ct_model_conditions(m)[i], cpp.conditions()[i]);
  EXPECT_EQ(ct_model_conditions(m)[cpp.conditions().size()], nullptr);

  // Offline, with progress counted.
  const ct_style style{condition_.c_str(), nullptr, 1.0};
  ct_animation a;
  int64_t calls = 0;
  auto count = [](int64_t, int64_t, void* user) {
    ++*static_cast<int64_t*>(user);
    return 1;
  };
  ASSERT_EQ(ct_animate(m, speech.data(), speech.size(), tmpl_.data(), tmpl_.size(), &style, count, &calls, &a), CT_OK)
      << ct_last_error();
  const Animation ref = cpp.animate(speech, tmpl_, {condition_});
  EXPECT_EQ(a.frames, gold_frames);
  EXPECT_EQ(calls, gold_frames);
  EXPECT_EQ(a.vertex_dim, ref.vertex_dim);
  EXPECT_EQ(a.fps, ref.fps);
  EXPECT_EQ(std::vector<float>(a.vertices, a.vertices + a.frames * a.vertex_dim), ref.vertices);
  ct_animation_free(&a);
  EXPECT_EQ(a.vertices, nullptr);

  // Streaming: the same odd-sized pieces through C and through C++.
  ct_stream* s = nullptr;
  ASSERT_EQ(ct_stream_create(m, tmpl_.data(), tmpl_.size(), &style, nullptr, &s), CT_OK) << ct_last_error();
  ct_model_destroy(m);  // the stream keeps what it needs
  std::vector<float> c_frames;
  const size_t pieces[] = {17, 1001, 333, 4097, 1};
  for (size_t i = 0, k = 0; i < speech.size(); ++k) {
    const size_t n = std::min(pieces[k % 5], speech.size() - i);
    const float* f = nullptr;
    int64_t nf = -1;
    ASSERT_EQ(ct_stream_push(s, speech.data() + i, n, &f, &nf), CT_OK) << ct_last_error();
    ASSERT_GE(nf, 0);
    if (nf) c_frames.insert(c_frames.end(), f, f + nf * ct_stream_vertex_dim(s));
    else EXPECT_EQ(f, nullptr);
    i += n;
  }
  const float* f = nullptr;
  int64_t nf = -1;
  ASSERT_EQ(ct_stream_finish(s, &f, &nf), CT_OK) << ct_last_error();
  c_frames.insert(c_frames.end(), f, f + nf * ct_stream_vertex_dim(s));
  EXPECT_EQ(ct_stream_frames_emitted(s), gold_frames);

  Stream cs = cpp.stream(tmpl_.data(), tmpl_.size(), {condition_});
  EXPECT_EQ(ct_stream_latency(s), cs.latency_s());
  EXPECT_GT(ct_stream_latency(s), 0);
  EXPECT_EQ(ct_stream_fps(s), cs.fps());
  std::vector<float> cpp_frames;
  for (size_t i = 0, k = 0; i < speech.size(); ++k) {
    const size_t n = std::min(pieces[k % 5], speech.size() - i);
    auto p = cs.push(speech.data() + i, n);
    cpp_frames.insert(cpp_frames.end(), p.begin(), p.end());
    i += n;
  }
  auto rest = cs.finish();
  cpp_frames.insert(cpp_frames.end(), rest.begin(), rest.end());
  ct_stream_destroy(s);
  EXPECT_EQ(static_cast<int64_t>(c_frames.size()), gold_frames * static_cast<int64_t>(tmpl_.size()));
  EXPECT_TRUE(c_frames == cpp_frames) << "C stream vs C++ stream: max |diff| " << max_diff(c_frames, cpp_frames);
}

INSTANTIATE_TEST_SUITE_P(Golden, CApiGolden, ::testing::ValuesIn(test::kGoldenCases), test::golden_case_name);

TEST(CApiFiles, LoadFaceAndAudioGiveTheCppApisBuffers) {
  const std::string ply = test::source_dir() + "/models/synth_face.ply";
  ct_face face;
  ASSERT_EQ(ct_load_face(ply.c_str(), nullptr, &face), CT_OK) << ct_last_error();
  const Face ref = load_face(ply);
  EXPECT_EQ(std::vector<float>(face.vertices, face.vertices + face.vertices_len), ref.vertices);
  EXPECT_EQ(std::vector<int32_t>(face.triangles, face.triangles + face.triangles_len), ref.faces);
  EXPECT_GT(face.triangles_len, 0u);
  ct_face_free(&face);
  EXPECT_EQ(face.vertices, nullptr);
  EXPECT_EQ(std::string(ct_version()), version());
}

}  // namespace
