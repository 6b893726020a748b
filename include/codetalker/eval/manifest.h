// What `codetalker test` ran, written beside its outputs as <save_folder>/test.json, so that
// `codetalker eval` scores them with the dataset's own ground-truth frame rate, ground truth
// and conditions, with no flags (docs/EVALUATION.md).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "codetalker/eval/metrics.h"

namespace codetalker::eval {

struct TestManifest {
  int stage = 2;  // 1: reconstructions <save_folder>/npy/<stem>.npy; 2: <save_folder>/<stem>_condition_<C>.npy
  Dataset dataset = Dataset::Vocaset;  // the config's `dataset`
  int64_t gt_stride = 1;               // ground-truth file frames per predicted frame (VOCASET 2)
  int64_t frame_window = 1;            // stage I: 2^quant_factor (outputs cut to a multiple of it)
  std::string gt_dir, templates;       // absolute: <data_root>/<vertices_path>, <data_root>/<template_file>
  struct Sequence {
    std::string stem;
    std::vector<std::string> conditions;  // stage II: the training subjects it was predicted with
  };
  std::vector<Sequence> sequences;
};

inline constexpr const char* kTestManifestFile = "test.json";

// Writes <save_folder>/test.json atomically.
void write_test_manifest(const std::string& save_folder, const TestManifest& m);
// <folder>/test.json, or the one of its parent for a stage-I npy/ folder; nullopt when there is
// none. A malformed one is a FormatError naming it. `path` receives the file read.
std::optional<TestManifest> find_test_manifest(const std::string& folder, std::string* path = nullptr);

}  // namespace codetalker::eval
