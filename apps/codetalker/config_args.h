// `--config FILE [KEY VALUE ...]`, shared by the commands that take a released-style config.
#pragma once

#include <CLI/CLI.hpp>

#include <string>
#include <vector>

#include "codetalker/io/config.h"

namespace codetalker::cli {

struct ConfigArgs {
  std::string path;
  std::vector<std::string> overrides;
  void add_to(CLI::App& sub);
  // Loads the file, registers codetalker's extra keys and applies the overrides.
  io::Config load() const;
};

}  // namespace codetalker::cli
