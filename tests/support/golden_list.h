// The golden cases of ../shared/golden (see its README): where each case's inputs, the
// original's outputs and its checkpoints are. No LibTorch (the C API tests use it too);
// tests/models/golden_cases.h adds the tensor helpers of the parity tests.
#pragma once

#include <gtest/gtest.h>

#include <cctype>
#include <fstream>
#include <ostream>
#include <string>

#include <nlohmann/json.hpp>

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

// A case's files: dir = golden/<case> (inputs in input/, outputs in stage2_*/), and
// the stage-II config, checkpoints and wav2vec2 folder of its checkpoint folder.
struct GoldenFiles {
  std::string dir, config, stage2, stage1, wav2vec2;
};
// false when shared/ or the case is absent (then CT_SHARED_ABSENT).
inline bool golden_files(const GoldenCase& c, GoldenFiles* f) {
  f->dir = shared_path(std::string("golden/") + c.golden);
  const std::string ck = shared_path(std::string("golden/") + c.ckpt);
  if (f->dir.empty() || ck.empty()) return false;
  f->config = ck + "/config/" + c.dataset + "/stage2.yaml";
  f->stage2 = ck + "/" + c.stage2;
  f->stage1 = ck + "/" + c.stage1;
  f->wav2vec2 = ck + "/facebook/wav2vec2-base-960h";
  return true;
}

inline nlohmann::json read_json(const std::string& path) {
  std::ifstream f(path);
  return nlohmann::json::parse(f);
}

// How gtest prints a case (instead of its bytes).
inline void PrintTo(const GoldenCase& c, std::ostream* os) { *os << c.golden; }

// gtest parameter names: "golden_tiny_100_vocaset".
inline std::string golden_case_name(const ::testing::TestParamInfo<GoldenCase>& p) {
  std::string n = p.param.golden;
  for (char& ch : n)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return n;
}

}  // namespace codetalker::test
