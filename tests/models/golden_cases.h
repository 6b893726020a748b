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

}  // namespace codetalker::test
