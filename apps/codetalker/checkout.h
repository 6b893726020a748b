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

// The bundled model (models/synth_*.pth.tar, config/synth) and its face (models/synth_face.ply),
// as `demo` and a bare `serve` use them. Error when they are not found.
struct BundledModel {
  std::string config, checkpoint, vqvae, wav2vec2, face;
};
BundledModel bundled_model();

}  // namespace codetalker::cli
