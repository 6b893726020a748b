// Helpers shared by the tests: where ../shared is, temporary folders, skips.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace codetalker::test {

// The shared/ reference folder ($CODETALKER_SHARED overrides the build-time path).
std::string shared_dir();
// Whether missing shared/ material fails tests instead of skipping them ($CODETALKER_REQUIRE_GOLDEN=1).
bool shared_required();
const char* shared_absent_prefix();  // "" or the reason a missing file is a failure
// shared_dir() + "/" + rel, or "" when shared/ or that file is absent.
std::string shared_path(const std::string& rel);
// A fresh empty directory under the build tree for this process (build/test-tmp/<name>-<pid>),
// left in place for inspection.
std::string temp_dir(const std::string& name);
std::string source_dir();
// The codetalker CLI of this build ("" when it is built without LibTorch).
std::string cli_path();
std::string binary_dir();
// Whether `/usr/bin/python3 -c "import torch, numpy"` works (for cross-checks).
bool have_python_torch();
// Runs a shell command, returns its exit status; stdout+stderr go to *output.
int run_command(const std::string& cmd, std::string* output = nullptr);
// Pearson's correlation of two equally long series.
double correlation(const std::vector<double>& a, const std::vector<double>& b);

}  // namespace codetalker::test

// Ends the current test because shared/ material is missing: a skip, or a failure when
// CODETALKER_REQUIRE_GOLDEN=1 (set by .ci/run, so CI cannot pass with the parity tests skipped).
// Streams like GTEST_SKIP(): `CT_SHARED_ABSENT << "shared/golden absent";`
#define CT_SHARED_ABSENT                                                                         \
  return GTEST_MESSAGE_(::codetalker::test::shared_absent_prefix(),                              \
                        ::codetalker::test::shared_required() ? ::testing::TestPartResult::kFatalFailure \
                                                              : ::testing::TestPartResult::kSkip)

// Ends the current test (see CT_SHARED_ABSENT) when a shared/ file is missing, saying which.
#define CT_REQUIRE_SHARED(var, rel)                                          \
  const std::string var = ::codetalker::test::shared_path(rel);              \
  if (var.empty()) CT_SHARED_ABSENT << "shared file absent: " << (rel) << " (shared/ at " \
                                    << ::codetalker::test::shared_dir() << ")"
