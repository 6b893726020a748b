// The inference engine (issue 6) against the released outputs in ../shared/golden
// and against the reference path in the same process.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "codetalker/infer/engine.h"
#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "infer/gemv.h"
#include "golden_cases.h"
#include "test_support.h"
#include "tiny_dataset.h"

using namespace codetalker;

namespace {

using Case = test::GoldenCase;
const auto& kCases = test::kGoldenCases;
using test::max_abs;
using test::npy;
using test::read_json;

class EngineParity : public test::Stage2Golden {
 protected:
  void SetUp() override {
    test::Stage2Golden::SetUp();
    if (IsSkipped()) return;
    model_ = load_codetalker(cfg_, paths_);
    model_->eval();
    style_ = {condition_index(cfg_, manifest_["condition"].get<std::string>()), std::nullopt, 1.0};
  }
  CodeTalker model_{nullptr};
  Style style_;
};

TEST_P(EngineParity, ExactModeMatchesGoldenCodesAndVertices) {
  torch::NoGradGuard ng;
  PredictTrace trace;
  infer::EngineStats st;
  auto out = infer::predict(model_, audio_, template_, style_, {infer::Mode::Exact, 32}, &trace, {}, &st);
  expect_golden_predict(out, trace);
  const std::string p = dir_ + "/stage2_predict/";
  EXPECT_EQ(st.frames, out.size(0));
  EXPECT_GT(st.loop_flops, 0);
  auto feat = npy(p + "feat_out.npy");
  EXPECT_LE(max_abs(trace.feat_out - feat), 1e-4 * max_abs(feat));
}

TEST_P(EngineParity, ExactModeMatchesGoldenStyleInterpolation) {
  torch::NoGradGuard ng;
  auto sj = read_json(dir_ + "/stage2_style/style.json");
  Style style{condition_index(cfg_, sj["condition"].get<std::string>()),
              condition_index(cfg_, sj["condition2"].get<std::string>()), sj["style_weight"].get<double>()};
  auto out = infer::predict(model_, audio_, template_, style, {infer::Mode::Exact, 32});
  auto gold = npy(dir_ + "/stage2_style/vertices.npy");
  ASSERT_EQ(out.sizes(), gold.sizes());
  EXPECT_LE(max_abs(out - gold), 1e-4 * max_abs(gold - template_));
}

// The packed kernel (infer/gemv.h packed_gemm) computes the same float32 products as LibTorch
// in another order: exact mode with and without it picks the same codes, and the vertices agree
// to float32 rounding.
TEST_P(EngineParity, PackedProductsGiveTheExactModeOfTheModelsOwnWeights) {
  if (!infer::packed_gemm_available()) GTEST_SKIP() << "this CPU has no AVX-512F";
  torch::NoGradGuard ng;
  auto weights = infer::EngineWeights::prepare(model_, /*cached=*/false);
  const auto* packs = weights->stage_one_packs();
  ASSERT_NE(packs, nullptr);
  ASSERT_FALSE(packs->layers.empty());
  ASSERT_TRUE(packs->layers[0].qkv.defined()) << "the model's stage-I matrices were not packed";
  PredictTrace tp, tu;
  infer::EngineOptions packed{infer::Mode::Exact, 32}, unpacked = packed;
  packed.weights = unpacked.weights = weights;
  unpacked.packed_products = false;
  auto a = infer::predict(model_, audio_, template_, style_, packed, &tp);
  auto b = infer::predict(model_, audio_, template_, style_, unpacked, &tu);
  EXPECT_TRUE(torch::equal(tp.indices, tu.indices));
  EXPECT_LE(max_abs(a - b), 1e-5 * max_abs(b - template_));
  EXPECT_FALSE(torch::equal(a, b)) << "the unpacked run took the packed path too";
}

TEST_P(EngineParity, WindowCoveringTheClipEqualsExactAndSmallWindowsStayClose) {
  torch::NoGradGuard ng;
  PredictTrace te, tw;
  auto exact = infer::predict(model_, audio_, template_, style_, {infer::Mode::Exact, 32}, &te);
  const int64_t T = exact.size(0);
  // W ≥ T: the window holds the whole prefix and the final decode is one window.
  auto wide = infer::predict(model_, audio_, template_, style_, {infer::Mode::Window, T}, &tw);
  EXPECT_TRUE(torch::equal(tw.indices, te.indices));
  EXPECT_TRUE(torch::equal(wide, exact));
  // Small windows: every frame is still produced; motion stays in the range of the exact one.
  const double scale = max_abs(exact - template_);
  for (int64_t w : {2, 4, 8}) {
    auto win = infer::predict(model_, audio_, template_, style_, {infer::Mode::Window, w});
    ASSERT_EQ(win.sizes(), exact.sizes()) << "W=" << w;
    EXPECT_TRUE(torch::isfinite(win).all().item<bool>()) << "W=" << w;
    EXPECT_LE(max_abs(win - template_), 10 * scale) << "W=" << w;
  }
}

// Cached mode with a one-frame window runs each new frame alone through the stage-I
// transformer, as window mode with W = 1 does by recomputing: the two must agree.
TEST_P(EngineParity, CachedModeWithAOneFrameWindowEqualsWindowModeWithOne) {
  torch::NoGradGuard ng;
  PredictTrace tw, tc;
  auto win = infer::predict(model_, audio_, template_, style_, {infer::Mode::Window, 1}, &tw);
  infer::EngineOptions full{infer::Mode::Cached, 1};
  full.half_weights = false;  // the algorithm alone; reduced-precision products are checked below
  full.bf16_products = false;
  auto cached = infer::predict(model_, audio_, template_, style_, full, &tc);
  ASSERT_EQ(cached.sizes(), win.sizes());
  EXPECT_TRUE(torch::equal(tc.indices, tw.indices));
  EXPECT_LE(max_abs(tc.step_frames - tw.step_frames), 1e-4 * max_abs(tw.step_frames));
  EXPECT_LE(max_abs(cached - win), 1e-4 * max_abs(win - template_));
  // A wider cached window sees more frames than the newest: its loop differs from W = 1.
  PredictTrace t8;
  full.window = 8;
  auto c8 = infer::predict(model_, audio_, template_, style_, full, &t8);
  EXPECT_GT(max_abs(t8.step_frames - tw.step_frames), 1e-3 * max_abs(tw.step_frames));
  // Half-precision loop weights and bfloat16 encoder/decode products (the defaults where the CPU
  // has the kernels), each alone and together, and int8 loop weights: close to float32.
  const double motion = max_abs(c8 - template_);
  infer::EngineOptions half_only{infer::Mode::Cached, 8}, bf16_only{infer::Mode::Cached, 8}, int8{infer::Mode::Cached, 8};
  half_only.bf16_products = false;
  bf16_only.half_weights = false;
  int8.int8_weights = true;
  auto c8h = infer::predict(model_, audio_, template_, style_, half_only);
  auto c8b = infer::predict(model_, audio_, template_, style_, bf16_only);
  auto c8d = infer::predict(model_, audio_, template_, style_, {infer::Mode::Cached, 8});
  PredictTrace tq;
  auto c8q = infer::predict(model_, audio_, template_, style_, int8, &tq);
  const double same_codes = tq.indices.eq(t8.indices).to(torch::kDouble).mean().item<double>();
  std::printf("cached W=8 vs float32, max |diff| / max motion: half %.3g, bf16 %.3g, both %.3g, bf16 + int8 %.3g "
              "(codes as float32's: %.4f)\n",
              max_abs(c8h - c8) / motion, max_abs(c8b - c8) / motion, max_abs(c8d - c8) / motion,
              max_abs(c8q - c8) / motion, same_codes);
  EXPECT_LE(max_abs(c8h - c8), 2e-2 * motion);
  EXPECT_LE(max_abs(c8b - c8), 2e-2 * motion);
  EXPECT_LE(max_abs(c8d - c8), 2e-2 * motion);
  // int8 loop weights move the quantizer's input by ~1%: a few codes flip (measured 95.8% /
  // 99.5% / 100% kept on the three golden models), each flip a step of the codebook.
  EXPECT_GE(same_codes, 0.9);
  if (infer::gemv_kernels_available() && nn::bf16_products_available()) {
    // Where the kernels exist each option really changes the products (none is silently ignored).
    EXPECT_GT(max_abs(c8h - c8), 0.0);
    EXPECT_GT(max_abs(c8b - c8), 0.0);
    EXPECT_GT(max_abs(c8q - c8d), 0.0);
  }
}

TEST_P(EngineParity, ReferenceModeIsTheReleasedPredict) {
  torch::NoGradGuard ng;
  auto ref = infer::predict(model_, audio_, template_, style_, {infer::Mode::Reference, 32});
  auto direct = model_->predict(audio_, template_, style_);
  EXPECT_TRUE(torch::equal(ref, direct));
}

INSTANTIATE_TEST_SUITE_P(Golden, EngineParity, ::testing::ValuesIn(kCases),
                         test::golden_case_name);

TEST(EngineModes, ParseAndName) {
  EXPECT_EQ(infer::parse_mode("exact"), infer::Mode::Exact);
  EXPECT_EQ(infer::parse_mode("window"), infer::Mode::Window);
  EXPECT_EQ(infer::parse_mode("reference"), infer::Mode::Reference);
  EXPECT_EQ(infer::parse_mode("cached"), infer::Mode::Cached);
  EXPECT_STREQ(infer::mode_name(infer::Mode::Window), "window");
  EXPECT_STREQ(infer::mode_name(infer::Mode::Cached), "cached");
  EXPECT_THROW(infer::parse_mode("fast"), Error);
}

CodeTalkerConfig small_config(Variant dataset = Variant::Vocaset) { return test::small_stage2_config(dataset); }

// The window decode cross-fades overlapping windows: with codes whose decode is
// the same in every window (a constant clip), the result equals the full decode.
TEST(EngineDecode, WindowedDecodeOfAConstantClipEqualsTheFullDecode) {
  torch::manual_seed(3);
  const CodeTalkerConfig c = small_config();
  CodeTalker m(c);
  m->eval();
  torch::NoGradGuard ng;
  auto frame = torch::randn({c.vq.zquant_dim, c.vq.face_quan_num});
  auto codes = frame.repeat({1, 40}).unsqueeze(0);  // (1, C, 40·H)
  auto full = m->autoencoder->decode(codes).squeeze(0);
  auto win = infer::decode_codes(m, codes, {infer::Mode::Window, 4});
  ASSERT_EQ(win.sizes(), full.sizes());
  EXPECT_LE(max_abs(win - full), 1e-4 * max_abs(full));
  // A varying clip: windows differ from the full decode, but only by a bounded amount.
  auto varied = torch::randn({1, c.vq.zquant_dim, 40 * c.vq.face_quan_num});
  auto w2 = infer::decode_codes(m, varied, {infer::Mode::Window, 4});
  EXPECT_FALSE(torch::allclose(w2, m->autoencoder->decode(varied).squeeze(0)));
}

// A clip longer than the released decoder's 600 frames and than the speech encoder's
// whole-clip limit: window and cached modes encode the audio in blocks and bound the
// cross-modal context, and still produce every frame with one memory row set per frame.
TEST(EngineLongClips, WindowAndCachedModesAnimateEveryFrameOfA25SecondClip) {
  for (Variant v : {Variant::Vocaset, Variant::BIWI}) {
    torch::manual_seed(5);
    CodeTalkerConfig c = small_config(v);
    CodeTalker m(c);
    m->eval();
    torch::NoGradGuard ng;
    {
      const double b = 1.0 / std::sqrt(static_cast<double>(c.feature_dim));
      m->feat_map->weight.uniform_(-b, b);  // released zero init: every code would be equal
    }
    auto audio = torch::randn({1, 25 * 16000});
    auto tmpl = torch::zeros({1, c.vertice_dim});
    const int64_t frames = m->frames_for_samples(audio.size(1));
    ASSERT_GT(frames, 600);
    PredictTrace te;
    auto exact = infer::predict(m, audio, tmpl, {0, std::nullopt, 1.0}, {infer::Mode::Exact, 8}, &te);
    ASSERT_EQ(exact.size(0), frames);
    for (infer::Mode mode : {infer::Mode::Window, infer::Mode::Cached}) {
      SCOPED_TRACE(infer::mode_name(mode));
      PredictTrace t;
      auto out = infer::predict(m, audio, tmpl, {0, std::nullopt, 1.0}, {mode, 8}, &t);
      ASSERT_EQ(out.sizes(), exact.sizes());
      EXPECT_EQ(t.audio_features.sizes(), te.audio_features.sizes());
      EXPECT_TRUE(torch::isfinite(out).all().item<bool>());
      // Blocks of audio and a bounded context change the result, but not its scale.
      EXPECT_FALSE(torch::equal(out, exact));
      EXPECT_LE(max_abs(out), 10 * max_abs(exact));
    }
  }
}

}  // namespace
