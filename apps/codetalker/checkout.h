// Files that ship with the codetalker checkout (config/, models/), found from
// the working directory, the checkout the executable was built in, or the
// installed tree's share/codetalker.
#pragma once

#include <filesystem>
#include <string>

namespace codetalker::cli {

// The folder holding `relative`: the working directory when it has it, else the
// nearest ancestor A of the executable's folder (build/codetalker → ..) that has
// it, or whose A/share/codetalker has it (an installed PREFIX/bin/codetalker →
// PREFIX/share/codetalker); empty when none does.
std::filesystem::path checkout_root_with(const std::string& relative);

}  // namespace codetalker::cli
