// Helpers shared by the tests: where ../shared is, temporary folders, skips.
#pragma once

#include <gtest/gtest.h>

#include <string>

namespace codetalker::test {

// The shared/ reference folder ($CODETALKER_SHARED overrides the build-time path).
std::string shared_dir();
// shared_dir() + "/" + rel, or "" when shared/ or that file is absent.
std::string shared_path(const std::string& rel);
// A fresh empty directory under the build tree for this process (build/test-tmp/<name>-<pid>),
// left in place for inspection.
std::string temp_dir(const std::string& name);
std::string source_dir();
std::string binary_dir();
// Whether `/usr/bin/python3 -c "import torch, numpy"` works (for cross-checks).
bool have_python_torch();
// Runs a shell command, returns its exit status; stdout+stderr go to *output.
int run_command(const std::string& cmd, std::string* output = nullptr);

}  // namespace codetalker::test

// Skips the current test when a shared/ file is missing, saying which.
#define CT_REQUIRE_SHARED(var, rel)                                                  \
  const std::string var = ::codetalker::test::shared_path(rel);                      \
  if (var.empty()) GTEST_SKIP() << "shared file absent: " << (rel) << " (shared/ at " \
                                << ::codetalker::test::shared_dir() << ")"
