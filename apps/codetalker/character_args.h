// The flags that name a user's rig in predict, demo and serve: --rig RIG (or demo's
// --character), its -mesh, and --fit; turned into character::CharacterOptions.
#pragma once

#include <CLI/CLI.hpp>

#include <string>

#include "codetalker/character.h"

namespace codetalker::cli {

struct CharacterArgs {
  std::string rig, rig_mesh, fit;
  // Adds `flag` (the rig file, described by `help`), `flag`-mesh and --fit (both need `flag`).
  CLI::Option* add_to(CLI::App& sub, const std::string& flag, const std::string& help);
  bool given() const { return !rig.empty(); }
  character::CharacterOptions options(bool quiet) const;
};

}  // namespace codetalker::cli
