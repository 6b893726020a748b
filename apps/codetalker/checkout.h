// Files that ship with the codetalker checkout (config/, models/), found from
// the working directory or from the checkout the executable was built in.
#pragma once

#include <filesystem>
#include <string>

namespace codetalker::cli {

// The folder holding `relative`: the working directory when it has it, else the
// nearest ancestor of the executable's folder (build/codetalker → ..) that has
// it; empty when neither does.
std::filesystem::path checkout_root_with(const std::string& relative);

}  // namespace codetalker::cli
