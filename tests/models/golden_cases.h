// The golden cases of ../shared/golden (see its README) and helpers shared by
// the parity tests of stage I, wav2vec2, stage II and the inference engines.
#pragma once

#include <torch/torch.h>

#include <cctype>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "test_support.h"

namespace codetalker::test {

struct GoldenCase {
  const char* golden;   // folder under golden/ with inputs and the original's outputs
  const char* ckpt;     // checkpoint folder (laid out like the released repository)
  const char* dataset;  // config/<dataset>/
  const char* stage1;
  const char* stage2;
};

inline const GoldenCase kGoldenCases[] = {
    {"golden-tiny-100/vocaset", "ckpt-tiny-100", "vocaset", "vocaset/vocaset_stage1.pth.tar", "vocaset/vocaset_stage2.pth.tar"},
    {"golden-tiny-100/BIWI", "ckpt-tiny-100", "BIWI", "BIWI/biwi_stage1.pth.tar", "BIWI/biwi_stage2.pth.tar"},
    {"golden-tiny-real/vocaset", "ckpt-tiny-real", "vocaset", "vocaset/vocaset_stage1.pth.tar", "vocaset/vocaset_stage2.pth.tar"},
};

inline torch::Tensor npy(const std::string& path) { return to_tensor(io::read_npy(path)); }
inline double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }
inline nlohmann::json read_json(const std::string& path) {
  std::ifstream f(path);
  return nlohmann::json::parse(f);
}
// gtest parameter names: "golden_tiny_100_vocaset".
inline std::string golden_case_name(const ::testing::TestParamInfo<GoldenCase>& p) {
  std::string n = p.param.golden;
  for (char& ch : n)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return n;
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
