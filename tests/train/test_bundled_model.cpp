// The bundled demo model (models/synth_stage{1,2}.pth.tar) against two baselines
// on held-out synthetic sentences of seen subjects (sentences 41-44, never used
// for training): the quality gate of issue 9 — LVE at least 3x below the static
// template's and below that of the sequence's own mean frame (an oracle constant
// face), and MVE below the static template's. The data generator and the model
// are deterministic, so the numbers are those of models/README.md.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/eval/metrics.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

// The held-out sentences 41-44 of every subject (the generator is deterministic per
// subject, so only those are written).
std::string held_out_dataset(const std::string& name) {
  const std::string data = test::temp_dir(name);
  data::synth::SynthOptions o;
  o.out = data;
  o.sentences = 1;
  o.heldout = 4;
  o.quiet = true;
  data::synth::write_synth_dataset(o);
  return data;
}

AnimatorOptions bundled_model(EngineMode mode = EngineMode::Exact, int64_t window = 32) {
  const std::string root = test::source_dir();
  AnimatorOptions ao;
  ao.config = root + "/config/synth/stage2.yaml";
  ao.checkpoint = root + "/models/synth_stage2.pth.tar";
  ao.vqvae = root + "/models/synth_stage1.pth.tar";
  ao.wav2vec2 = root + "/config/synth/wav2vec2";
  ao.mode = mode;
  ao.window = window;
  return ao;
}

}  // namespace

TEST(BundledModel, MeetsTheQualityGateOnHeldOutSentences) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string data = held_out_dataset("bundled-gate");
  Animator anim(bundled_model());
  auto templates = io::pickle::load_array_dict(data + "/templates.pkl");
  const auto lips = eval::read_region(data + "/regions/lve.txt", false, anim.vertex_dim() / 3);
  const auto upper = eval::read_region(data + "/regions/fdd.txt", false, anim.vertex_dim() / 3);
  std::vector<eval::SequenceMetrics> model, still, mean;
  for (int s = 1; s <= 6; ++s)
    for (int n = 41; n <= 44; ++n) {
      char stem[64];
      std::snprintf(stem, sizeof stem, "SynthFace_%02d_sentence%02d", s, n);
      const std::string subject = data::subject_of(stem);
      eval::Motion gt = eval::load_motion(data + "/vertices_npy/" + stem + ".npy", 0, 2);  // 60 -> 30 fps
      auto tmpl = templates.at(subject).to_floats();
      Animation a = anim.animate_file(data + "/wav/" + stem + ".wav", tmpl, {subject, "", 1.0});
      eval::Motion pred{a.frames, a.vertex_dim / 3, a.vertices};
      if (pred.frames < gt.frames) gt.frames = pred.frames, gt.data.resize(gt.frames * gt.vertices * 3);
      eval::Motion flat{gt.frames, gt.vertices, {}}, avg{gt.frames, gt.vertices, {}};
      std::vector<float> m(gt.vertices * 3, 0.0f);
      for (int64_t t = 0; t < gt.frames; ++t)
        for (size_t k = 0; k < m.size(); ++k) m[k] += gt.frame(t)[k] / gt.frames;
      for (int64_t t = 0; t < gt.frames; ++t) {
        flat.data.insert(flat.data.end(), tmpl.begin(), tmpl.end());
        avg.data.insert(avg.data.end(), m.begin(), m.end());
      }
      model.push_back(eval::evaluate_sequence(gt, pred, tmpl, lips, upper));
      still.push_back(eval::evaluate_sequence(gt, flat, tmpl, lips, upper));
      mean.push_back(eval::evaluate_sequence(gt, avg, tmpl, lips, upper));
    }
  const auto am = eval::aggregate(model), as = eval::aggregate(still), amean = eval::aggregate(mean);
  std::printf("held-out LVE (24 sequences, %lld frames): model %.4e, static template %.4e, mean frame %.4e; "
              "FDD model %.4e; MVE model %.4e, static %.4e\n",
              static_cast<long long>(am.frames), am.lve, as.lve, amean.lve, am.fdd, am.mve, as.mve);
  std::printf("target gate (3x below static, below mean frame): %s\n",
              am.lve * 3 < as.lve && am.lve < amean.lve ? "met" : "NOT met");
  EXPECT_LT(3 * am.lve, as.lve);
  EXPECT_LT(am.lve, amean.lve);
  EXPECT_LT(am.mve, as.mve);
}

// Smoothness on the unseen test subject (SynthFace_08, sentences 21-30 of the VOCASET test
// split, made in memory): the predicted displacement is at most twice as rough over the skin
// as the ground truth's (roughness: mean |d_v - mean of its neighbours' d|), its mean
// frame-to-frame acceleration is no larger than the truth's, and the lips stay 3x closer
// than the static template's (issue 20).
TEST(BundledModel, AsSmoothAsTheTruthOnTheTestSubject) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  data::synth::SynthOptions o;
  const auto subjects = data::synth::plan_subjects(o);
  const data::synth::SubjectInfo& test_subject = subjects.back();
  ASSERT_EQ(test_subject.split, "test");
  const data::synth::Face face = data::synth::make_face(test_subject.shape);
  const std::vector<float>& tmpl = face.mesh.vertices;
  const int64_t V = face.mesh.num_vertices();
  const auto nb = io::vertex_neighbours(face.mesh.faces, V);
  Animator anim(bundled_model());
  ASSERT_EQ(anim.vertex_dim(), 3 * V);
  std::vector<eval::SequenceMetrics> model, still;
  double rough_gt = 0, rough_pred = 0, acc_gt = 0, acc_pred = 0;
  int n = 0;
  for (int k = 21; k <= 30; ++k, ++n) {
    const auto sp = data::synth::synthesize(data::synth::sentence_texts()[static_cast<size_t>(k - 1)], test_subject.voice);
    const io::Array m60 = data::synth::animate(
        face, data::synth::motion_curves(sp.phonemes, sp.duration(), 60.0, test_subject.style, 7000 + k));
    const float* src = reinterpret_cast<const float*>(m60.bytes());
    eval::Motion gt{0, V, {}};
    for (int64_t t = 0; t < m60.shape[0]; t += 2, ++gt.frames)  // 60 -> 30 fps, as the loader
      gt.data.insert(gt.data.end(), src + t * 3 * V, src + (t + 1) * 3 * V);
    Animation a = anim.animate(sp.samples, tmpl, {anim.conditions().front(), "", 1.0});
    eval::Motion pred{a.frames, V, a.vertices};
    const int64_t T = std::min(pred.frames, gt.frames);
    gt.frames = pred.frames = T;
    gt.data.resize(T * V * 3);
    pred.data.resize(T * V * 3);
    eval::Motion flat{T, V, {}};
    for (int64_t t = 0; t < T; ++t) flat.data.insert(flat.data.end(), tmpl.begin(), tmpl.end());
    model.push_back(eval::evaluate_sequence(gt, pred, tmpl, face.lips, face.upper_face));
    still.push_back(eval::evaluate_sequence(gt, flat, tmpl, face.lips, face.upper_face));
    rough_gt += eval::displacement_roughness(gt, tmpl, nb);
    rough_pred += eval::displacement_roughness(pred, tmpl, nb);
    acc_gt += eval::mean_acceleration(gt);
    acc_pred += eval::mean_acceleration(pred);
  }
  const auto am = eval::aggregate(model), as = eval::aggregate(still);
  std::printf("test subject %s, sentences 21-30 (%lld frames): LVE model %.4e, static template %.4e (%.1fx); "
              "roughness model %.4e, truth %.4e (%.2fx); acceleration model %.4e, truth %.4e (%.2fx)\n",
              test_subject.name.c_str(), static_cast<long long>(am.frames), am.lve, as.lve, as.lve / am.lve,
              rough_pred / n, rough_gt / n, rough_pred / rough_gt, acc_pred / n, acc_gt / n, acc_pred / acc_gt);
  EXPECT_LT(3 * am.lve, as.lve);
  EXPECT_LE(rough_pred, 2 * rough_gt);
  EXPECT_LE(acc_pred, acc_gt);
}

// The approximate engine modes on the same held-out clips: their lip error against the
// truth stays next to exact mode's (the deviation between them is small beside the
// model's own error), which is what the default window W = 32 is chosen by.
TEST(BundledModel, WindowAndCachedModesStayNextToExactOnHeldOutSentences) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string data = held_out_dataset("bundled-modes");
  auto templates = io::pickle::load_array_dict(data + "/templates.pkl");
  struct Variant {
    EngineMode mode;
    int64_t window;
    const char* name;
    bool bf16 = true, int8 = false;  // cached mode's reduced-precision products (AnimatorOptions)
  };
  const Variant variants[] = {{EngineMode::Exact, 32, "exact"},        {EngineMode::Window, 8, "window W=8"},
                              {EngineMode::Window, 16, "window W=16"}, {EngineMode::Window, 32, "window W=32"},
                              {EngineMode::Window, 64, "window W=64"}, {EngineMode::Cached, 8, "cached W=8"},
                              {EngineMode::Cached, 16, "cached W=16"}, {EngineMode::Cached, 32, "cached W=32"},
                              {EngineMode::Cached, 64, "cached W=64"},
                              {EngineMode::Cached, 32, "cached W=32 float32 encoder", false, false},
                              {EngineMode::Cached, 32, "cached W=32 int8 loop", true, true}};
  std::vector<std::vector<float>> exact_out;
  double exact_lve = 0;
  for (const Variant& v : variants) {
    AnimatorOptions ao = bundled_model(v.mode, v.window);
    ao.bf16_products = v.bf16;
    ao.int8_weights = v.int8;
    Animator anim(ao);
    const auto lips = eval::read_region(data + "/regions/lve.txt", false, anim.vertex_dim() / 3);
    std::vector<eval::SequenceMetrics> vs_truth, vs_exact;
    size_t k = 0;
    for (int s = 1; s <= 6; ++s)
      for (int n = 41; n <= 44; ++n, ++k) {
        char stem[64];
        std::snprintf(stem, sizeof stem, "SynthFace_%02d_sentence%02d", s, n);
        const std::string subject = data::subject_of(stem);
        eval::Motion gt = eval::load_motion(data + "/vertices_npy/" + stem + ".npy", 0, 2);
        auto tmpl = templates.at(subject).to_floats();
        Animation a = anim.animate_file(data + "/wav/" + stem + ".wav", tmpl, {subject, "", 1.0});
        if (v.mode == EngineMode::Exact) exact_out.push_back(a.vertices);
        eval::Motion pred{a.frames, a.vertex_dim / 3, a.vertices};
        eval::Motion ref{a.frames, a.vertex_dim / 3, exact_out[k]};
        if (pred.frames < gt.frames) gt.frames = pred.frames, gt.data.resize(gt.frames * gt.vertices * 3);
        vs_truth.push_back(eval::evaluate_sequence(gt, pred, tmpl, lips, lips));
        vs_exact.push_back(eval::evaluate_sequence(ref, pred, tmpl, lips, lips));
      }
    const double lve = eval::aggregate(vs_truth).lve, dev = eval::aggregate(vs_exact).lve;
    if (v.mode == EngineMode::Exact) exact_lve = lve;
    std::printf("%-28s LVE vs truth %.4e   vs exact %.4e\n", v.name, lve, dev);
    // Every W the docs list (models/README.md measured: deviation 0.16x / 0.08x / 0.01x / 3e-5x the
    // model's own LVE for window W = 8/16/32/64, 0.23x / 0.12x / 0.07x / 0.05x cached).
    if (v.mode != EngineMode::Exact) {
      EXPECT_LT(dev, (v.window <= 8 ? 0.35 : 0.25) * exact_lve) << v.name;
      EXPECT_LT(lve, 1.25 * exact_lve) << v.name;
    }
  }
}

// Streaming (issue 21) on the same held-out clips, at the default settings: the stream's frames
// (the loop's causal decodes, incremental or window speech encoder) against the truth and
// against offline cached mode. The deviation from offline is stated in docs/INFERENCE.md.
TEST(BundledModel, StreamsStayNextToOfflineCachedOnHeldOutSentences) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string data = held_out_dataset("bundled-stream");
  auto templates = io::pickle::load_array_dict(data + "/templates.pkl");
  Animator anim(bundled_model(EngineMode::Cached));
  const auto lips = eval::read_region(data + "/regions/lve.txt", false, anim.vertex_dim() / 3);
  double lve[3] = {0, 0, 0}, dev[2] = {0, 0};  // offline cached, incremental, window
  for (int enc = 0; enc < 2; ++enc) {
    std::vector<eval::SequenceMetrics> vs_truth, vs_offline, offline_truth;
    for (int s = 1; s <= 6; ++s)
      for (int n = 41; n <= 44; ++n) {
        char stem[64];
        std::snprintf(stem, sizeof stem, "SynthFace_%02d_sentence%02d", s, n);
        const std::string subject = data::subject_of(stem);
        eval::Motion gt = eval::load_motion(data + "/vertices_npy/" + stem + ".npy", 0, 2);
        auto tmpl = templates.at(subject).to_floats();
        const auto speech = load_audio(data + "/wav/" + stem + ".wav");
        Animation off = anim.animate(speech, tmpl, {subject, "", 1.0});
        StreamSettings ss;
        ss.window_encoder = enc == 1;
        Stream st = anim.stream(tmpl.data(), tmpl.size(), {subject, "", 1.0}, ss);
        std::vector<float> frames;
        for (size_t i = 0; i < speech.size(); i += 320) {
          auto f = st.push(speech.data() + i, std::min<size_t>(320, speech.size() - i));
          frames.insert(frames.end(), f.begin(), f.end());
        }
        auto f = st.finish();
        frames.insert(frames.end(), f.begin(), f.end());
        ASSERT_EQ(frames.size(), off.vertices.size());
        eval::Motion pred{off.frames, off.vertex_dim / 3, frames}, ref{off.frames, off.vertex_dim / 3, off.vertices};
        if (pred.frames < gt.frames) gt.frames = pred.frames, gt.data.resize(gt.frames * gt.vertices * 3);
        vs_truth.push_back(eval::evaluate_sequence(gt, pred, tmpl, lips, lips));
        vs_offline.push_back(eval::evaluate_sequence(ref, pred, tmpl, lips, lips));
        if (enc == 0) offline_truth.push_back(eval::evaluate_sequence(gt, ref, tmpl, lips, lips));
      }
    if (enc == 0) lve[0] = eval::aggregate(offline_truth).lve;
    lve[enc + 1] = eval::aggregate(vs_truth).lve;
    dev[enc] = eval::aggregate(vs_offline).lve;
  }
  std::printf("offline cached LVE vs truth %.4e; stream incremental: vs truth %.4e, vs offline %.4e; "
              "stream window encoder: vs truth %.4e, vs offline %.4e\n",
              lve[0], lve[1], dev[0], lve[2], dev[1]);
  // Measured on the bundled model retrained with scheduled sampling (issue 20), bfloat16 encoder
  // products: offline cached 1.15e-5 against the truth; incremental 2.02e-5 (1.33e-5 from
  // offline), window encoder 1.81e-5 (9.72e-6). The incremental encoder costs ~1/5 of the window
  // encoder's compute but its 5/3 interpolation drifts from offline's clip-fitted one along each
  // clip (docs/INFERENCE.md): 1.12x / 1.37x the window encoder's (on the previous model, whose
  // lips followed its own previous frame more than the speech: 0.92x / 1.06x). These bounds
  // guard against it getting worse.
  EXPECT_LT(lve[1], 1.25 * lve[2]);
  EXPECT_LT(dev[0], 1.5 * dev[1]);
  EXPECT_LT(lve[1], 2.0 * lve[0]);
}
