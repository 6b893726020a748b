// The commands a user runs, as whole `codetalker` processes: predict (every engine mode, style
// interpolation, OBJ frames and video), reconstruct, audio-features, stream, train/test and
// demo, each on real outputs (the original's golden outputs where they exist, otherwise a
// result known another way), and the bad inputs users make: each ends with exit status 1,
// a message naming the file or value and what is wrong, and no output file left behind.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "codetalker/io/audio.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "golden_list.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

std::string cli() { return test::cli_path(); }
torch::Tensor npy(const std::string& path) { return to_tensor(io::read_npy(path)); }
double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }

// Files in `dir` (outputs and temporaries alike).
std::vector<std::string> files_in(const std::string& dir) {
  std::vector<std::string> out;
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path().filename().string());
  return out;
}

// Runs `cmd`, which must fail: exit status 1, every `needles` in the message, and `out_dir`
// still empty (no output, no temporary).
void expect_refused(const std::string& cmd, const std::vector<std::string>& needles, const std::string& out_dir) {
  std::string log;
  EXPECT_EQ(test::run_command(cmd, &log), 1) << cmd << "\n" << log;
  for (const auto& n : needles) EXPECT_NE(log.find(n), std::string::npos) << "'" << n << "' not in: " << log;
  EXPECT_TRUE(files_in(out_dir).empty()) << cmd << ": left " << (files_in(out_dir).empty() ? "" : files_in(out_dir)[0]);
}

// The first golden case (VOCASET layout, tiny-100 checkpoints) through the CLI.
class CliGolden : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!test::golden_files(test::kGoldenCases[0], &f_)) CT_SHARED_ABSENT << "shared/golden absent";
    manifest_ = test::read_json(f_.dir + "/manifest.json");
    condition_ = manifest_["condition"].get<std::string>();
    wav_ = f_.dir + "/input/speech.wav";
    template_ = f_.dir + "/input/template.npy";
    out_ = test::temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    predict_ = cli() + " -q predict --config " + f_.config + " --checkpoint " + f_.stage2 + " --vqvae " + f_.stage1 +
               " --wav2vec2 " + f_.wav2vec2;
  }
  // predict on the golden clip with `args`; returns the animation.
  torch::Tensor predict(const std::string& args, const std::string& name) {
    const std::string out = out_ + "/" + name + ".npy";
    std::string log;
    EXPECT_EQ(test::run_command(predict_ + " --wav " + wav_ + " --template " + template_ + " " + args + " --out " + out, &log), 0)
        << log;
    return fs::exists(out) ? npy(out) : torch::Tensor();
  }
  test::GoldenFiles f_;
  nlohmann::json manifest_;
  std::string condition_, wav_, template_, out_, predict_;
};

TEST_F(CliGolden, PredictEveryModeAndStyleInterpolationAgainstTheOriginal) {
  const auto gold = npy(f_.dir + "/stage2_predict/vertices.npy");
  const auto tmpl = npy(template_).reshape({1, -1});
  const double scale = max_abs(gold - tmpl);
  const auto exact = predict("--condition " + condition_, "exact");
  ASSERT_TRUE(exact.defined());
  ASSERT_EQ(exact.sizes(), gold.sizes());
  EXPECT_LE(max_abs(exact - gold), 1e-4 * scale);
  const auto reference = predict("--condition " + condition_ + " --mode reference", "reference");
  ASSERT_TRUE(reference.defined());
  EXPECT_LE(max_abs(reference - gold), 1e-4 * scale);
  // A window holding the whole clip is the exact computation.
  const auto wide = predict("--condition " + condition_ + " --mode window --window 64", "wide");
  ASSERT_TRUE(wide.defined());
  EXPECT_TRUE(torch::equal(wide, exact));
  // Cached with W = 1 runs each frame alone, as window mode with W = 1 (half weights: 2e-2).
  const auto w1 = predict("--condition " + condition_ + " --mode window --window 1", "w1");
  const auto c1 = predict("--condition " + condition_ + " --mode cached --window 1", "c1");
  ASSERT_TRUE(w1.defined() && c1.defined());
  ASSERT_EQ(c1.sizes(), w1.sizes());
  EXPECT_LE(max_abs(c1 - w1), 2e-2 * scale);
  EXPECT_GT(max_abs(w1 - exact), 1e-3 * scale) << "a one-frame window is not the exact computation";
  // Style interpolation.
  const auto style = test::read_json(f_.dir + "/stage2_style/style.json");
  const auto mixed = predict("--condition " + style["condition"].get<std::string>() + " --condition2 " +
                                 style["condition2"].get<std::string>() + " --style-weight " +
                                 std::to_string(style["style_weight"].get<double>()),
                             "style");
  const auto gold_style = npy(f_.dir + "/stage2_style/vertices.npy");
  ASSERT_TRUE(mixed.defined());
  ASSERT_EQ(mixed.sizes(), gold_style.sizes());
  EXPECT_LE(max_abs(mixed - gold_style), 1e-4 * max_abs(gold_style - tmpl));
}

TEST_F(CliGolden, PredictRefusesBadInputAndWritesNothing) {
  const std::string bad = test::temp_dir("cli_predict_inputs");
  const std::string dir = out_ + "/outputs";
  fs::create_directories(dir);
  const std::string out = " --out " + dir + "/anim.npy";
  const std::string cond = " --condition " + condition_;
  // A template of 99 vertices for a 100-vertex model.
  auto t = npy(template_).reshape({-1, 3}).slice(0, 0, 99).contiguous();
  io::write_npy(bad + "/t99.npy", from_tensor(t));
  // 100 samples: less audio than one animation frame needs.
  io::write_wav(bad + "/short.wav", std::vector<float>(100, 0.1f), 16000);
  std::ofstream(bad + "/noise.wav") << "RIFF not really";
  const std::string base = predict_ + " --template " + template_;
  expect_refused(base + " --wav " + bad + "/missing.wav" + cond + out, {bad + "/missing.wav", "does not exist"}, dir);
  expect_refused(base + " --wav " + bad + "/noise.wav" + cond + out, {bad + "/noise.wav", "cannot decode audio"}, dir);
  expect_refused(base + " --wav " + bad + "/short.wav" + cond + out, {bad + "/short.wav", "too short"}, dir);
  expect_refused(base + " --wav " + wav_ + " --condition Nobody" + out, {"unknown condition subject 'Nobody'", condition_},
                 dir);
  expect_refused(base + " --wav " + wav_ + cond + " --condition2 Nobody --style-weight 0.5" + out, {"'Nobody'"}, dir);
  expect_refused(predict_ + " --template " + bad + "/t99.npy --wav " + wav_ + cond + out, {bad + "/t99.npy", "99 vertices", "expects 100"},
                 dir);
  // A stage I of another dataset (BIWI, other vertex count) for this VOCASET config.
  test::GoldenFiles biwi;
  ASSERT_TRUE(test::golden_files(test::kGoldenCases[1], &biwi));
  expect_refused(cli() + " -q predict --config " + f_.config + " --checkpoint " + f_.stage2 + " --vqvae " + biwi.stage1 +
                     " --wav2vec2 " + f_.wav2vec2 + " --template " + template_ + " --wav " + wav_ + cond + out,
                 {biwi.stage1}, dir);
  expect_refused(base + " --wav " + wav_ + cond + " --mode fastest" + out, {"--mode", "fastest"}, dir);
}

TEST_F(CliGolden, ReconstructAndAudioFeaturesAgainstTheOriginal) {
  const std::string ck = fs::path(f_.stage1).parent_path().parent_path().string();
  const std::string recon = out_ + "/recon.npy", codes = out_ + "/codes.npy";
  const std::string s1cfg = ck + "/config/vocaset/stage1.yaml";
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q reconstruct --config " + s1cfg + " --checkpoint " + f_.stage1 + " --vertices " +
                                  f_.dir + "/input/s1_vertices.npy --template " + template_ + " --out " + recon +
                                  " --codes " + codes,
                              &log),
            0)
      << log;
  const auto gold_recon = npy(f_.dir + "/stage1_forward/recon.npy").reshape({-1});
  EXPECT_LE(max_abs(npy(recon).reshape({-1}) - gold_recon), 1e-4 * max_abs(gold_recon));
  EXPECT_TRUE(torch::equal(npy(codes).to(torch::kLong).reshape({-1}),
                           npy(f_.dir + "/stage1_forward/indices.npy").to(torch::kLong).reshape({-1})));

  const std::string feats = out_ + "/features.npy", norm = out_ + "/normalised.npy";
  ASSERT_EQ(test::run_command(cli() + " -q audio-features --wav " + wav_ + " --wav2vec2 " + f_.wav2vec2 + " --checkpoint " +
                                  f_.stage2 + " --dataset vocaset --out " + feats + " --normalized-out " + norm,
                              &log),
            0)
      << log;
  const auto gold_feats = npy(f_.dir + "/stage2_predict/w2v_last_hidden_state.npy").squeeze(0);
  const auto ours = npy(feats);
  ASSERT_EQ(ours.sizes(), gold_feats.sizes());
  EXPECT_LE(max_abs(ours - gold_feats), 1e-4 * max_abs(gold_feats));
  const auto gold_input = npy(f_.dir + "/input/audio_input.npy").reshape({-1});
  EXPECT_LE(max_abs(npy(norm).reshape({-1}) - gold_input), 1e-5 * max_abs(gold_input));

  // Bad input: frames of 99 vertices for a 100-vertex model; a checkpoint that is not one.
  const std::string dir = out_ + "/bad";
  fs::create_directories(dir);
  const std::string v99 = test::temp_dir("cli_reconstruct_inputs") + "/v99.npy";
  io::write_npy(v99, from_tensor(npy(f_.dir + "/input/s1_vertices.npy").reshape({-1, 300}).slice(1, 0, 297).contiguous()));
  expect_refused(cli() + " -q reconstruct --config " + s1cfg + " --checkpoint " + f_.stage1 + " --vertices " + v99 +
                     " --template " + template_ + " --out " + dir + "/r.npy",
                 {v99, "is not (T, 300)"}, dir);
  expect_refused(cli() + " -q reconstruct --config " + s1cfg + " --checkpoint " + template_ + " --vertices " + f_.dir +
                     "/input/s1_vertices.npy --template " + template_ + " --out " + dir + "/r.npy",
                 {template_}, dir);
  expect_refused(cli() + " -q audio-features --wav " + template_ + " --wav2vec2 " + f_.wav2vec2 + " --out " + dir + "/f.npy",
                 {template_, "cannot decode audio"}, dir);
}

// The stream with unbounded context and look-ahead is the offline window engine's loop:
// its frames are the frames the original fed back at each step (step_frames) + template.
TEST_F(CliGolden, StreamReproducesTheOriginalsLoop) {
  const std::string frames = out_ + "/stream.npy";
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q stream --config " + f_.config + " --checkpoint " + f_.stage2 + " --vqvae " +
                                  f_.stage1 + " --wav2vec2 " + f_.wav2vec2 + " --template " + template_ + " --condition " +
                                  condition_ + " --wav " + wav_ +
                                  " --mode window --window 1000 --context 1000 --lookahead 1000 --format npy --out " +
                                  frames,
                              &log),
            0)
      << log;
  const auto steps = npy(f_.dir + "/stage2_predict/step_frames.npy").reshape({-1, 300});
  const auto got = npy(frames).reshape({-1, 300}) - npy(template_).reshape({1, -1});
  ASSERT_EQ(got.sizes(), steps.sizes());
  EXPECT_LE(max_abs(got - steps), 1e-4 * max_abs(steps));
  const std::string dir = out_ + "/bad";
  fs::create_directories(dir);
  expect_refused(cli() + " -q stream --config " + f_.config + " --checkpoint " + f_.stage2 + " --vqvae " + f_.stage1 +
                     " --wav2vec2 " + f_.wav2vec2 + " --template " + template_ + " --condition Nobody --wav " + wav_ +
                     " --format npy --out " + dir + "/s.npy",
                 {"'Nobody'"}, dir);
}

// A config copied away from its wav2vec2 folder: the error names the missing folder, not only the
// speech encoder's shape mismatch that the built-in base-960h architecture then meets.
TEST(CliBundled, ACopiedConfigWithoutItsWav2vec2FolderNamesIt) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string out = test::temp_dir("cli_w2v_missing");
  fs::copy_file(root + "/config/synth/stage2.yaml", out + "/stage2.yaml");
  std::string log;
  EXPECT_NE(test::run_command(cli() + " -q predict --config " + out + "/stage2.yaml --checkpoint " + root +
                                  "/models/synth_stage2.pth.tar --vqvae " + root + "/models/synth_stage1.pth.tar --template " +
                                  root + "/models/synth_face.ply --wav " + root + "/models/synth_face.ply --condition SynthFace_01 --out " +
                                  out + "/anim.npy",
                              &log),
            0);
  EXPECT_NE(log.find("no wav2vec2 folder was found at '" + out + "/config/synth/wav2vec2'"), std::string::npos) << log;
  EXPECT_NE(log.find("wav2vec2model_path in " + out + "/stage2.yaml"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out + "/anim.npy"));
}

// The bundled model: OBJ frames equal the animation, the video exists; the demo.
TEST(CliBundled, PredictWritesObjFramesAndVideoAndTheDemoRuns) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string out = test::temp_dir("cli_bundled");
  const std::string wav = out + "/speech.wav";
  std::vector<float> speech(24000);
  for (size_t i = 0; i < speech.size(); ++i) speech[i] = 0.3f * float(std::sin(0.05 * double(i)) * std::sin(0.0004 * double(i)));
  io::write_wav(wav, speech, 16000);
  const std::string face = root + "/models/synth_face.ply";
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q predict --config " + root + "/config/synth/stage2.yaml --checkpoint " + root +
                                  "/models/synth_stage2.pth.tar --vqvae " + root + "/models/synth_stage1.pth.tar --wav2vec2 " +
                                  root + "/config/synth/wav2vec2 --template " + face + " --wav " + wav +
                                  " --condition SynthFace_01 --out " + out + "/anim.npy --obj-dir " + out +
                                  "/frames --render " + out + "/anim.mp4",
                              &log),
            0)
      << log;
  const auto anim = npy(out + "/anim.npy");
  const int64_t T = anim.size(0);
  EXPECT_NEAR(double(T), 45.0, 1.0);  // 1.5 s at 30 fps
  EXPECT_EQ(int64_t(files_in(out + "/frames").size()), T);
  const io::Mesh m = io::read_mesh(face);
  for (int64_t t : {int64_t(0), T - 1}) {
    char name[64];
    std::snprintf(name, sizeof name, "/frames/frame_%05lld.obj", static_cast<long long>(t));
    const io::Mesh frame = io::read_obj(out + name);
    EXPECT_EQ(frame.faces, m.faces) << name;
    const auto v = torch::tensor(frame.vertices);
    EXPECT_LE(max_abs(v - anim[t]), 1e-5) << name;
  }
  EXPECT_GT(fs::file_size(out + "/anim.mp4"), 10000u);

  const std::string demo = out + "/demo";
  ASSERT_EQ(test::run_command(cli() + " -q demo --wav " + wav + " --no-video --out " + demo, &log), 0) << log;
  EXPECT_TRUE(torch::equal(npy(demo + "/out.npy"), anim)) << "the demo is predict on the bundled model and face";
  const std::string bad = out + "/bad";
  expect_refused(cli() + " -q demo --wav " + face + " --no-video --out " + bad, {face, "cannot decode audio"}, bad);
  expect_refused(cli() + " -q demo --wav " + wav + " --condition Nobody --no-video --out " + bad, {"'Nobody'"}, bad);
}

// train then test (regression decoder) on a tiny dataset: `test` writes one prediction per
// test sequence and condition, each what `predict` gives for that clip, template and style.
TEST(CliTrainTest, TestPredictionsArePredictsOutputs) {
  const std::string root = test::make_tiny_dataset("cli-train-data");
  const std::string out = test::temp_dir("cli-train");
  const std::string v3 = std::to_string(test::kTinyVerts * 3);
  std::string overrides;
  for (const auto& o : test::tiny_overrides(root, out + "/s1")) overrides += " " + o;
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q train --config " + test::source_dir() + "/config/vocaset/stage1.yaml" + overrides +
                                  " in_dim " + v3 + " epochs 2",
                              &log),
            0)
      << log;
  const std::string w2v = test::write_tiny_wav2vec2_config(out + "/wav2vec2");
  std::string s2;
  for (const auto& o : test::tiny_overrides(root, out + "/s2")) s2 += " " + o;
  s2 += " in_dim " + v3 + " vertice_dim " + v3 + " feature_dim 32 num_layers 1 vqvae_pretrained_path " + out +
        "/s1/model/model.pth.tar wav2vec2model_path " + w2v;
  const std::string cfg = test::source_dir() + "/config/vocaset/stage2.yaml";
  ASSERT_EQ(test::run_command(cli() + " -q train --config " + cfg + s2 + " epochs 2", &log), 0) << log;
  const std::string model = out + "/s2/model/model.pth.tar";
  ASSERT_EQ(test::run_command(cli() + " -q test --config " + cfg + s2 + " model_path " + model + " save_folder " + out +
                                  "/pred",
                              &log),
            0)
      << log;
  // SubjTest_TA sentences 21-22, every training subject's style; and test.json, the record `eval` reads.
  EXPECT_EQ(files_in(out + "/pred").size(), 2u * test::tiny_train_subjects().size() + 1);
  EXPECT_TRUE(std::filesystem::exists(out + "/pred/test.json"));
  const std::string stem = "SubjTest_TA_sentence21", subject = test::tiny_train_subjects()[1];
  ASSERT_EQ(test::run_command(cli() + " -q predict --config " + cfg + s2 + " --checkpoint " + model + " --wav " + root +
                                  "/wav/" + stem + ".wav --templates " + root + "/templates.pkl --subject SubjTest_TA" +
                                  " --condition " + subject + " --out " + out + "/one.npy",
                              &log),
            0)
      << log;
  const auto from_test = npy(out + "/pred/" + stem + "_condition_" + subject + ".npy");
  const auto from_predict = npy(out + "/one.npy");
  ASSERT_EQ(from_test.numel(), from_predict.numel());
  EXPECT_LE(max_abs(from_test.reshape({-1}) - from_predict.reshape({-1})), 1e-6 * (1 + max_abs(from_predict)));
  // A stage-I checkpoint where stage II's is expected.
  const std::string bad = out + "/bad";
  expect_refused(cli() + " -q test --config " + cfg + s2 + " model_path " + out + "/s1/model/model.pth.tar save_folder " + bad,
                 {out + "/s1/model/model.pth.tar"}, bad);
}


// prepare vocaset on the synthetic raw release of `prepare --bench`: the same sequences as
// the bench's own run; a damaged or missing raw release is refused naming the file.
TEST(CliPrepare, VocasetFromARawReleaseAndDamagedReleases) {
  const std::string work = test::temp_dir("cli_prepare");
  std::string log;
  ASSERT_EQ(test::run_command(cli() + " -q prepare vocaset --bench --out " + work + "/bench", &log), 0) << log;
  const std::string raw = work + "/bench/raw", out = work + "/out";
  ASSERT_EQ(test::run_command(cli() + " -q prepare vocaset --raw " + raw + " --out " + out, &log), 0) << log;
  const auto written = files_in(out + "/vertices_npy");
  EXPECT_EQ(written.size(), 12u);
  for (const auto& f : written)
    EXPECT_TRUE(torch::equal(npy(out + "/vertices_npy/" + f), npy(work + "/bench/out/vertices_npy/" + f))) << f;
  EXPECT_EQ(files_in(out + "/wav").size(), 12u);
  EXPECT_TRUE(fs::exists(out + "/templates.pkl"));

  const std::string missing = work + "/no-such-release";
  expect_refused(cli() + " -q prepare vocaset --raw " + missing + " --out " + work + "/o1", {missing}, work + "/o1");
  // data_verts.npy cut short: its header promises more rows than the file holds.
  const std::string damaged = work + "/damaged";
  fs::create_directories(damaged);
  for (const auto& e : fs::directory_iterator(raw)) fs::copy(e.path(), damaged + "/" + e.path().filename().string());
  fs::resize_file(damaged + "/data_verts.npy", fs::file_size(damaged + "/data_verts.npy") / 2);
  EXPECT_EQ(test::run_command(cli() + " -q prepare vocaset --raw " + damaged + " --out " + work + "/o2", &log), 1) << log;
  EXPECT_NE(log.find(damaged + "/data_verts.npy"), std::string::npos) << log;
  EXPECT_TRUE(files_in(work + "/o2/vertices_npy").empty());
}

// The bundled model's files and a 1.5 s clip (for the commands below).
struct Bundled {
  std::string root = test::source_dir(), face = root + "/models/synth_face.ply", wav;
  std::string predict() const {
    return cli() + " -q predict --config " + root + "/config/synth/stage2.yaml --checkpoint " + root +
           "/models/synth_stage2.pth.tar --vqvae " + root + "/models/synth_stage1.pth.tar --wav2vec2 " + root +
           "/config/synth/wav2vec2 --template " + face + " --wav " + wav + " --condition SynthFace_01";
  }
};

bool make_bundled(const std::string& dir, Bundled* b) {
  if (!fs::exists(b->root + "/models/synth_stage2.pth.tar")) return false;
  b->wav = dir + "/speech.wav";
  std::vector<float> speech(24000);
  for (size_t i = 0; i < speech.size(); ++i) speech[i] = 0.3f * float(std::sin(0.05 * double(i)) * std::sin(0.0004 * double(i)));
  io::write_wav(b->wav, speech, 16000);
  return true;
}

// A command's outputs appear together on success or not at all: every path is checked before
// any work, everything is written to temporaries and put in place at the end.
TEST(CliOutputs, AFailedCommandLeavesNoneOfItsOutputs) {
  const std::string in = test::temp_dir("cli_outputs_in"), out = test::temp_dir("cli_outputs");
  Bundled b;
  if (!make_bundled(in, &b)) GTEST_SKIP() << "bundled model absent";
  // An output that cannot be written: refused before the others are written.
  expect_refused(b.predict() + " --out " + out + "/a.npy --glb " + out + "/a.glb --render /proc/nope/x.mp4",
                 {"/proc/nope/x.mp4"}, out);
  // A failure after the animation (the .glb's mesh has faces beyond the face's vertices).
  const io::Mesh m = io::read_mesh(b.face);
  {
    std::ofstream obj(in + "/bad_faces.obj");
    for (size_t i = 0; i < m.vertices.size(); i += 3)
      obj << "v " << m.vertices[i] << " " << m.vertices[i + 1] << " " << m.vertices[i + 2] << "\n";
    obj << "f 1 2 " << m.num_vertices() + 6 << "\n";
  }
  const std::string bad_mesh = in + "/bad_faces.obj";
  expect_refused(b.predict() + " --out " + out + "/a.npy --glb " + out + "/a.glb --mesh " + bad_mesh, {bad_mesh}, out);
  expect_refused(b.predict() + " --out " + out + "/sub/a.npy --obj-dir " + out + "/frames --glb " + out +
                     "/sub/a.glb --mesh " + bad_mesh,
                 {bad_mesh}, out);  // nor the folders made for them
  // demo: an unknown style after the speech is synthesised; an unknown voice.
  expect_refused(cli() + " -q demo --condition SynthFace_09 --no-video --out " + out + "/demo", {"'SynthFace_09'"}, out);
  expect_refused(cli() + " -q demo --voice nosuchvoice --no-video --out " + out + "/demo", {"nosuchvoice"}, out);
  // study make: --wav-dir without the clips' speech.
  fs::create_directories(in + "/a");
  fs::create_directories(in + "/b");
  fs::create_directories(in + "/nowav");
  std::vector<float> rest(m.vertices);
  for (int t = 1; t < 3; ++t) rest.insert(rest.end(), m.vertices.begin(), m.vertices.end());
  for (const char* side : {"a", "b"})
    io::write_npy(in + "/" + side + "/clip.npy", io::Array::from_floats(rest, {3, 3 * m.num_vertices()}));
  expect_refused(cli() + " -q study make --a " + in + "/a --b " + in + "/b --names A,B --mesh " + b.face +
                     " --wav-dir " + in + "/nowav --dataset vocaset --size 64 --out " + out + "/study",
                 {"clip"}, out);
  // And the same commands succeed with everything in place.
  std::string log;
  ASSERT_EQ(test::run_command(b.predict() + " --out " + out + "/ok/a.npy --glb " + out + "/ok/a.glb --obj-dir " + out +
                                  "/ok/frames",
                              &log),
            0)
      << log;
  EXPECT_EQ(files_in(out + "/ok").size(), 4u) << "a.npy, a.glb, a.wav, frames/";
  EXPECT_FALSE(files_in(out + "/ok/frames").empty());
  fs::copy_file(b.wav, in + "/nowav/clip.wav");
  ASSERT_EQ(test::run_command(cli() + " -q study make --a " + in + "/a --b " + in + "/b --names A,B --mesh " + b.face +
                                  " --wav-dir " + in + "/nowav --dataset vocaset --size 64 --out " + out + "/study",
                              &log),
            0)
      << log;
  EXPECT_EQ(files_in(out + "/study/videos").size(), 2u);
  EXPECT_TRUE(fs::exists(out + "/study/study.yaml"));
  EXPECT_EQ(files_in(out).size(), 2u) << "ok/ and study/, no staging folder";
}

// Off a terminal (a log, CI, nohup) long work prints plain progress lines
// (CODETALKER_PROGRESS_INTERVAL seconds apart; 0 here: every update) and its summary; -q nothing.
TEST(CliOutputs, ProgressLinesWhenStderrIsNotATerminal) {
  const std::string in = test::temp_dir("cli_progress_in"), out = test::temp_dir("cli_progress");
  Bundled b;
  if (!make_bundled(in, &b)) GTEST_SKIP() << "bundled model absent";
  std::string log;
  const std::string demo = cli() + " demo --wav " + b.wav + " --no-video --out " + out + "/demo";
  ASSERT_EQ(test::run_command("CODETALKER_PROGRESS_INTERVAL=0 " + demo, &log), 0) << log;
  EXPECT_NE(log.find("animate SynthFace_01 1/"), std::string::npos) << log;
  EXPECT_NE(log.find("frames/s  ETA "), std::string::npos) << log;
  EXPECT_NE(log.find("animate SynthFace_01 done: "), std::string::npos) << log;
  EXPECT_EQ(log.find('\033'), std::string::npos) << "no terminal control codes in a log";
  ASSERT_EQ(test::run_command("CODETALKER_PROGRESS_INTERVAL=0 " + b.predict() + " --out " + out + "/a.npy", &log), 0) << log;
  EXPECT_EQ(log.find("predict "), std::string::npos) << "-q: " << log;
  ASSERT_EQ(test::run_command(demo, &log), 0) << log;  // the default interval: the summary only
  EXPECT_EQ(log.find("animate SynthFace_01 1/"), std::string::npos) << log;
  EXPECT_NE(log.find("animate SynthFace_01 done: "), std::string::npos) << log;
}

}  // namespace
