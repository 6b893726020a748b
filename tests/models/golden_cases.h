// The golden cases of ../shared/golden (golden_list.h) and helpers shared by
// the parity tests of stage I, wav2vec2, stage II and the inference engines.
#pragma once

#include <torch/torch.h>

#include <string>

#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "golden_list.h"
#include "test_support.h"

namespace codetalker::test {

inline torch::Tensor npy(const std::string& path) { return to_tensor(io::read_npy(path)); }
inline double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }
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
