// The neutral face a command animates or reconstructs: `--template FILE`
// (.ply/.obj mesh or .npy (V,3)/(V*3,)) or `--templates T.pkl --subject S`.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::cli {

struct TemplateArgs {
  std::string file, templates, subject;
  void add_to(CLI::App& sub);
  bool given() const { return !file.empty() || !templates.empty(); }
  // V*3 coordinates; throws naming the missing flag or subject.
  std::vector<float> load() const;
  // load(), refused naming the file when it is not a face of `vertices` vertices.
  std::vector<float> load(int64_t vertices) const;
  // Triangles of --template when it is a mesh (empty otherwise).
  std::vector<int32_t> faces() const;
};

}  // namespace codetalker::cli
