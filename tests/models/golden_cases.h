// The golden cases of ../shared/golden (golden_list.h) and helpers shared by
// the parity tests of stage I, wav2vec2, stage II and the inference engines.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "golden_list.h"
#include "test_support.h"

namespace codetalker::test {

inline torch::Tensor npy(const std::string& path) { return to_tensor(io::read_npy(path)); }
inline double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }
// After one optimiser step from a fresh state Adam/AdamW moves each weight by about
// lr·g/(|g|+eps): where the gradient is decisive (|g| > 1e-4·max|g| of its tensor) the
// original's post-step weight is matched closely, so a wrong sign, a missed update or a wrong
// learning rate shows (each is off by ≥ 0.1·lr there; measured agreement: ≤ 4e-4·lr, the
// weights' float resolution). `params`: ours after the step.
// Returns how many weights were checked.
inline int64_t expect_post_step_weights(const std::map<std::string, torch::Tensor>& params,
                                        const NamedArrays& gold_after, const NamedArrays& gold_grads, double lr) {
  std::map<std::string, torch::Tensor> grads;
  for (const auto& kv : gold_grads) grads[kv.first] = to_tensor(kv.second);
  int64_t checked = 0;
  for (const auto& kv : gold_after) {
    auto p = params.find(kv.first);
    auto g = grads.find(kv.first);
    if (p == params.end() || g == grads.end()) continue;  // buffers, frozen weights
    const double gmax = max_abs(g->second);
    if (gmax == 0) continue;
    const auto decisive = g->second.abs() > 1e-4 * gmax;
    const auto diff = (p->second.detach() - to_tensor(kv.second)).abs().masked_select(decisive);
    if (diff.numel() == 0) continue;
    EXPECT_LE(diff.max().item<double>(), 0.005 * lr) << kv.first << " (" << diff.numel() << " decisive weights)";
    checked += diff.numel();
  }
  return checked;
}

// A stage-II golden case: config, checkpoint paths, manifest and the clip's inputs.
// Derived fixtures call Stage2Golden::SetUp() and return when IsSkipped().
class Stage2Golden : public ::testing::TestWithParam<GoldenCase> {
 protected:
  void SetUp() override {
    const GoldenCase& c = GetParam();
    dir_ = shared_path(std::string("golden/") + c.golden);
    ck_ = shared_path(std::string("golden/") + c.ckpt);
    if (dir_.empty() || ck_.empty()) CT_SHARED_ABSENT << "shared/golden absent: " << c.golden;
    cfg_ = io::Config::load(ck_ + "/config/" + c.dataset + "/stage2.yaml");
    register_extra_keys(cfg_);
    paths_ = {ck_ + "/" + c.stage2, ck_ + "/" + c.stage1, ck_ + "/facebook/wav2vec2-base-960h"};
    manifest_ = read_json(dir_ + "/manifest.json");
    audio_ = npy(dir_ + "/input/audio_input.npy").reshape({1, -1});
    template_ = npy(dir_ + "/input/template.npy").reshape({1, -1});
  }
  // The released predict's outputs (stage2_predict/): vertices, code indices and the
  // frames fed back at each step, within the stated tolerances.
  void expect_golden_predict(const torch::Tensor& out, const PredictTrace& trace) const {
    const std::string p = dir_ + "/stage2_predict/";
    auto gold = npy(p + "vertices.npy");
    ASSERT_EQ(out.sizes(), gold.sizes());
    EXPECT_TRUE(torch::equal(trace.indices, npy(p + "indices.npy").to(torch::kLong))) << "code indices differ";
    const double scale = max_abs(gold - template_);
    EXPECT_LE(max_abs(out - gold), 1e-4 * scale) << "max |vertex diff|, scale " << scale;
    auto steps = npy(p + "step_frames.npy");
    EXPECT_LE(max_abs(trace.step_frames - steps), 1e-4 * max_abs(steps));
  }
  std::string dir_, ck_;
  io::Config cfg_;
  StageIIPaths paths_;
  nlohmann::json manifest_;
  torch::Tensor audio_, template_;
};

}  // namespace codetalker::test
