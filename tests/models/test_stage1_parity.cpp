// Stage I against the original implementation's outputs in ../shared/golden.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/config.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage1.h"
#include "golden_cases.h"
#include "test_support.h"

using namespace codetalker;

namespace {

using Case = test::GoldenCase;
const auto& kCases = test::kGoldenCases;
using test::max_abs;
using test::npy;

class Stage1Parity : public ::testing::TestWithParam<Case> {
 protected:
  void SetUp() override {
    const Case& c = GetParam();
    dir_ = test::shared_path(std::string("golden/") + c.golden);
    const std::string ck = test::shared_path(std::string("golden/") + c.ckpt);
    if (dir_.empty() || ck.empty()) CT_SHARED_ABSENT << "shared/golden absent: " << c.golden;
    cfg_ = io::Config::load(ck + "/config/" + c.dataset + "/stage1.yaml");
    register_extra_keys(cfg_);
    checkpoint_ = ck + "/" + c.stage1;
    vertices_ = npy(dir_ + "/input/s1_vertices.npy").unsqueeze(0);
    template_ = npy(dir_ + "/input/template.npy").reshape({1, -1});
  }
  std::string dir_, checkpoint_;
  io::Config cfg_;
  torch::Tensor vertices_, template_;
};

TEST_P(Stage1Parity, ForwardMatchesCodesAndVertices) {
  VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg_), checkpoint_);
  m->eval();
  torch::NoGradGuard ng;
  VQOutput out = m->forward(vertices_, template_);
  const std::string f = dir_ + "/stage1_forward/";
  auto gold_idx = npy(f + "indices.npy").to(torch::kLong);
  ASSERT_EQ(out.quant.indices.sizes(), gold_idx.sizes());
  EXPECT_TRUE(torch::equal(out.quant.indices, gold_idx)) << "code indices differ";
  auto gold_z = npy(f + "z.npy");
  EXPECT_LE(max_abs(out.z - gold_z), 1e-4 * max_abs(gold_z));
  auto gold_recon = npy(f + "recon.npy");
  ASSERT_EQ(out.recon.sizes(), gold_recon.sizes());
  const double err = max_abs(out.recon - gold_recon), tol = 1e-4 * max_abs(gold_recon);
  EXPECT_LE(err, tol) << "max |recon diff| " << err;
  EXPECT_NEAR(out.quant.loss.item<double>(), npy(f + "emb_loss.npy").item<double>(),
              1e-5 * std::abs(npy(f + "emb_loss.npy").item<double>()));
  EXPECT_NEAR(out.quant.perplexity.item<double>(), npy(f + "perplexity.npy").item<double>(), 1e-4);
}

TEST_P(Stage1Parity, OneTrainingStepMatchesLossesGradientsAndWeights) {
  cfg_.set("dropout", "0");
  VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg_), checkpoint_);
  m->train();
  auto opt = make_optimizer(cfg_, *m);
  Stage1Losses l;
  Stage1Objective objective;
  objective.quant_loss_weight = cfg_.get_double("quant_loss_weight", 1.0);
  auto loss = objective.loss(m, vertices_, template_, &l);
  opt->zero_grad();
  loss.backward();

  std::ifstream jf(dir_ + "/stage1_train/losses.json");
  auto gold = nlohmann::json::parse(jf);
  EXPECT_NEAR(l.loss, gold["loss"].get<double>(), 1e-5 * gold["loss"].get<double>());
  EXPECT_NEAR(l.rec_loss, gold["rec_loss"].get<double>(), 1e-5 * gold["rec_loss"].get<double>());
  EXPECT_NEAR(l.quant_loss, gold["quant_loss"].get<double>(), 1e-5 * gold["quant_loss"].get<double>());

  auto grads = read_state_dict_file(dir_ + "/stage1_train/grads.pth");
  std::map<std::string, torch::Tensor> params;
  for (auto& kv : m->named_parameters()) params[kv.key()] = kv.value();
  ASSERT_EQ(grads.size(), params.size());
  for (auto& kv : grads) {
    ASSERT_TRUE(params.count(kv.first)) << kv.first;
    auto g = to_tensor(kv.second);
    const auto& ours = params[kv.first].grad();
    ASSERT_TRUE(ours.defined()) << "no gradient for " << kv.first;
    EXPECT_LE(max_abs(ours - g), 1e-4 * max_abs(g) + 1e-12) << kv.first;
  }

  opt->step();
  const int64_t checked = test::expect_post_step_weights(
      params, read_state_dict_file(dir_ + "/stage1_train/state_dict.pth.tar"), grads, cfg_.get_double("base_lr"));
  EXPECT_GT(checked, 1000);
}

INSTANTIATE_TEST_SUITE_P(Golden, Stage1Parity, ::testing::ValuesIn(kCases), test::golden_case_name);

}  // namespace
