// `codetalker bench --serve`: the HTTP server's load test (codetalker/serve/load_test.h).
#pragma once

#include <CLI/CLI.hpp>

#include <memory>
#include <string>

namespace codetalker::cli {

struct ServeBenchArgs {
  bool enabled = false;
  std::string wav, query = "/v1/animate", server_args;
  int requests = 48, rss_requests = 1000;
  void add_to(CLI::App& sub);
  int run(bool quiet) const;
};

}  // namespace codetalker::cli
