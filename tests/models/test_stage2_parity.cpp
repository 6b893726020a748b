// Stage II against the original implementation's outputs in ../shared/golden.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "golden_cases.h"
#include "test_support.h"

using namespace codetalker;

namespace {

using Case = test::GoldenCase;
const auto& kCases = test::kGoldenCases;
using test::max_abs;
using test::npy;
using test::read_json;

using Stage2Parity = test::Stage2Golden;

TEST_P(Stage2Parity, PredictMatchesCodesAndVertices) {
  CodeTalker m = load_codetalker(cfg_, paths_);
  m->eval();
  torch::NoGradGuard ng;
  Style style{condition_index(cfg_, manifest_["condition"].get<std::string>()), std::nullopt, 1.0};
  PredictTrace trace;
  auto out = m->predict(audio_, template_, style, &trace);
  expect_golden_predict(out, trace);
  const std::string p = dir_ + "/stage2_predict/";
  auto mem = npy(p + "audio_feature_map_out.npy");
  EXPECT_LE(max_abs(trace.audio_features - mem), 1e-4 * max_abs(mem));
}

TEST_P(Stage2Parity, StyleInterpolationMatches) {
  CodeTalker m = load_codetalker(cfg_, paths_);
  m->eval();
  torch::NoGradGuard ng;
  auto sj = read_json(dir_ + "/stage2_style/style.json");
  Style style{condition_index(cfg_, sj["condition"].get<std::string>()),
              condition_index(cfg_, sj["condition2"].get<std::string>()), sj["style_weight"].get<double>()};
  auto out = m->predict(audio_, template_, style);
  auto gold = npy(dir_ + "/stage2_style/vertices.npy");
  ASSERT_EQ(out.sizes(), gold.sizes());
  EXPECT_LE(max_abs(out - gold), 1e-4 * max_abs(gold - template_));
}

TEST_P(Stage2Parity, OneTrainingStepMatchesLossesGradientsAndWeights) {
  cfg_.set("dropout", "0");
  CodeTalker m = load_codetalker(cfg_, paths_);
  m->train();
  auto opt = make_stage2_optimizer(cfg_, *m);  // the production optimiser and parameter selection
  auto gold = read_json(dir_ + "/stage2_train/losses.json");
  StageIILosses l;
  auto loss = m->loss(audio_, template_, npy(dir_ + "/input/s2_vertices.npy").unsqueeze(0),
                      condition_index(cfg_, manifest_["condition"].get<std::string>()), gold["motion_weight"].get<double>(),
                      gold["reg_weight"].get<double>(), &l);
  opt->zero_grad();
  loss.backward();
  EXPECT_EQ(l.frames_used, gold["frames_used"].get<int64_t>());
  for (const char* k : {"loss", "loss_motion", "loss_reg"}) {
    const double g = gold[k].get<double>(), ours = k == std::string("loss") ? l.loss : k == std::string("loss_motion") ? l.loss_motion : l.loss_reg;
    EXPECT_NEAR(ours, g, 1e-5 * std::abs(g)) << k;
  }
  std::map<std::string, torch::Tensor> params;
  for (auto& kv : m->named_parameters()) params[kv.key()] = kv.value();
  auto grads = read_state_dict_file(dir_ + "/stage2_train/grads.pth");
  ASSERT_GT(grads.size(), 10u);
  for (auto& kv : grads) {
    ASSERT_TRUE(params.count(kv.first)) << kv.first;
    auto g = to_tensor(kv.second);
    const auto& ours = params[kv.first].grad();
    ASSERT_TRUE(ours.defined()) << "no gradient for " << kv.first;
    EXPECT_LE(max_abs(ours - g), 1e-4 * max_abs(g) + 1e-12) << kv.first;
  }
  for (auto& kv : params) {
    if (!kv.second.grad().defined() || kv.second.grad().abs().max().item<double>() == 0) continue;
    EXPECT_TRUE(std::any_of(grads.begin(), grads.end(), [&](auto& g) { return g.first == kv.first; }))
        << "unexpected gradient for " << kv.first;
  }
  opt->step();
  const int64_t checked = test::expect_post_step_weights(
      params, read_state_dict_file(dir_ + "/stage2_train/state_dict.pth.tar"), grads, cfg_.get_double("base_lr"));
  EXPECT_GT(checked, 1000);
}

INSTANTIATE_TEST_SUITE_P(Golden, Stage2Parity, ::testing::ValuesIn(kCases),
                         test::golden_case_name);

TEST(Stage2Masks, BiasedMaskEqualsTheReleasedTableFormula) {
  auto m = biased_causal_mask(4, 65, 30);
  EXPECT_TRUE(std::isinf(m[0][0][1].item<float>()));
  EXPECT_EQ(m[0][40][5].item<float>(), -0.25f * 1);   // floor(35/30) = 1
  EXPECT_EQ(m[1][64][0].item<float>(), -0.0625f * 2);  // floor(64/30) = 2
  EXPECT_EQ(m[3][10][10].item<float>(), 0.0f);
  auto long_mask = biased_causal_mask(4, 700, 25);  // beyond the original's 600
  EXPECT_EQ(long_mask[0][699][0].item<float>(), -0.25f * 27);
  auto a = alignment_mask(Variant::BIWI, 3, 6);
  EXPECT_FALSE(a[1][2].item<bool>());
  EXPECT_FALSE(a[1][3].item<bool>());
  EXPECT_TRUE(a[1][4].item<bool>());
}

}  // namespace
