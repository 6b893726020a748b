// Loading without the work a checkpoint overwrites (issue 21): the random initialisation skipped
// while constructing for a strict load, parameters sharing the checkpoint's (copy-on-write)
// mapping, and the folded feedback matrix in float blocks within its stated error bound.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include <cmath>

#include "codetalker/infer/bench.h"
#include "codetalker/infer/engine.h"
#include "codetalker/io/config.h"
#include "codetalker/models/load.h"
#include "codetalker/nn/skip_init.h"
#include "codetalker/nn/transformer.h"
#include "codetalker/models/state_dict.h"
#include "test_support.h"

using namespace codetalker;

TEST(SkipRandomInit, SamplersKeepValuesOtherOpsRun) {
  torch::NoGradGuard ng;
  auto t = torch::full({256}, 3.0f);
  {
    SkipRandomInit skip;
    t.uniform_();
    t.normal_();
    t.random_(0, 10);
    t.bernoulli_(0.5);
    t.exponential_();
    EXPECT_TRUE(torch::all(t == 3).item<bool>());
    auto r = torch::randn({8});  // allocated, not sampled: only the shape is promised
    EXPECT_EQ(r.numel(), 8);
    auto z = torch::zeros({4}) + 2;  // deterministic work still runs
    EXPECT_EQ(z.sum().item<float>(), 8.f);
    torch::nn::LayerNorm ln(torch::nn::LayerNormOptions({16}));
    EXPECT_TRUE(torch::all(ln->weight == 1).item<bool>());
    EXPECT_TRUE(SkipRandomInit::active());
    nn::PositionalEncoding pe(16, 0.1, 50);  // its table is a persistent buffer: allocated only
    EXPECT_EQ(pe->pe.sizes(), (std::vector<int64_t>{50, 1, 16}));
  }
  EXPECT_FALSE(SkipRandomInit::active());
  nn::PositionalEncoding pe(16, 0.1, 50);
  EXPECT_TRUE(torch::allclose(pe->pe.squeeze(1), nn::sinusoid_table(50, 16)));
  t.uniform_();  // guard gone: sampling again
  EXPECT_FALSE(torch::all(t == 3).item<bool>());
  EXPECT_TRUE(torch::all((t >= 0) & (t < 1)).item<bool>());
}

namespace {

VQConfig synth_vq() {
  io::Config cfg = io::Config::load(test::source_dir() + "/config/synth/stage1.yaml");
  register_extra_keys(cfg);
  return vq_config_from(cfg);
}

}  // namespace

// load_vq_autoencoder (skip-init construction + shared buffers) gives exactly the saved values;
// the loaded module may be written (copy-on-write) without changing the file.
TEST(LoadSharing, ExactValuesAndWritableWithoutTouchingTheFile) {
  torch::NoGradGuard ng;
  const std::string d = test::temp_dir("load_sharing");
  torch::manual_seed(3);
  VQAutoEncoder saved(synth_vq());
  const std::string ck = d + "/s1.pth.tar";
  write_state_dict_file(ck, state_dict(*saved));
  VQAutoEncoder loaded = load_vq_autoencoder(synth_vq(), ck);
  auto a = module_state(*saved), b = module_state(*loaded);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(torch::equal(a[i].second, b[i].second)) << a[i].first;
  }
  // Written in place as training would: private to this module, the file keeps its values.
  for (auto& p : loaded->parameters()) p.add_(1.0);
  VQAutoEncoder again = load_vq_autoencoder(synth_vq(), ck);
  auto c = module_state(*again);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::equal(a[i].second, c[i].second)) << a[i].first;
  auto first = loaded->parameters().front();
  auto orig = saved->parameters().front();
  EXPECT_TRUE(torch::allclose(first, orig + 1.0));
  // A double checkpoint still loads (converted copies, not shared buffers).
  NamedArrays dbl;
  for (auto& kv : module_state(*saved))
    dbl.emplace_back(kv.first, from_tensor(kv.second.is_floating_point() ? kv.second.to(torch::kDouble) : kv.second));
  write_state_dict_file(d + "/s1d.pth.tar", dbl);
  VQAutoEncoder conv = load_vq_autoencoder(synth_vq(), d + "/s1d.pth.tar");
  auto e = module_state(*conv);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::equal(a[i].second, e[i].second)) << a[i].first;
}

// folded_feedback: float products over blocks of kFoldBlock, summed in double, within
// γ_kFoldBlock·(|Wm||Wr|) of the product in double (+ the final rounding to float).
TEST(FoldedFeedback, WithinTheStatedBound) {
  torch::NoGradGuard ng;
  CodeTalker m = infer::random_model(test::source_dir() + "/config/synth/stage2.yaml", 5);
  // Weights of the magnitude training gives, not the uniform initialisation's only.
  m->vertice_map->weight.normal_(0, 0.05);
  m->autoencoder->decoder->output()->weight.normal_(0, 0.05);
  auto [w, b] = infer::folded_feedback(m);
  auto wm = m->vertice_map->weight.to(torch::kDouble);
  auto out = m->autoencoder->decoder->output();
  auto wr = out->weight.to(torch::kDouble);
  auto ref = wm.mm(wr);
  auto absprod = wm.abs().mm(wr.abs());
  const double u = std::ldexp(1.0, -24), n = static_cast<double>(infer::kFoldBlock);
  const double gamma = n * u / (1 - n * u);
  auto err = (w.to(torch::kDouble) - ref).abs();
  auto bound = gamma * absprod + u * ref.abs();
  EXPECT_TRUE(torch::all(err <= bound).item<bool>()) << "max err/bound " << (err / bound).max().item<double>();
  // And the usual error is far inside it: float blocks behave like the double fold to ~1e-6.
  EXPECT_LT((err / absprod).max().item<double>(), 2e-6);
  auto bref = m->vertice_map->bias.to(torch::kDouble) + wm.mv(out->bias.to(torch::kDouble));
  EXPECT_LT((b.to(torch::kDouble) - bref).abs().max().item<double>(), 4 * u * (bref.abs().max().item<double>() + 1));
}
