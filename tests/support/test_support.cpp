#include "test_support.h"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

namespace codetalker::test {

std::string shared_dir() {
  if (const char* e = std::getenv("CODETALKER_SHARED")) return e;
  return CODETALKER_SHARED_DIR;
}

bool shared_required() {
  const char* e = std::getenv("CODETALKER_REQUIRE_GOLDEN");
  return e && std::string(e) != "" && std::string(e) != "0";
}

const char* shared_absent_prefix() {
  return shared_required() ? "CODETALKER_REQUIRE_GOLDEN=1 and shared/ material is missing: " : "";
}

std::string shared_path(const std::string& rel) {
  std::string p = shared_dir() + "/" + rel;
  return std::filesystem::exists(p) ? p : std::string();
}

std::string source_dir() { return CODETALKER_SOURCE_DIR; }
std::string cli_path() { return CODETALKER_CLI_PATH; }
std::string binary_dir() { return CODETALKER_BINARY_DIR; }

std::string temp_dir(const std::string& name) {
  // One folder per process: ctest runs the tests of a suite in parallel processes.
  std::filesystem::path p = std::filesystem::path(CODETALKER_BINARY_DIR) / "test-tmp" /
                            (name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  double ma = 0, mb = 0;
  for (size_t i = 0; i < a.size(); ++i) ma += a[i], mb += b[i];
  ma /= static_cast<double>(a.size()), mb /= static_cast<double>(b.size());
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) sab += (a[i] - ma) * (b[i] - mb), saa += (a[i] - ma) * (a[i] - ma), sbb += (b[i] - mb) * (b[i] - mb);
  return sab / std::sqrt(saa * sbb);
}

int run_command(const std::string& cmd, std::string* output) {
  std::FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  std::array<char, 4096> buf;
  std::string out;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  int status = ::pclose(p);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

bool have_python_torch() {
  static const bool ok = run_command("/usr/bin/python3 -c 'import torch, numpy' >/dev/null") == 0;
  return ok;
}

}  // namespace codetalker::test
