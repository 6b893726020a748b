#include "template_args.h"

#include <filesystem>

#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

namespace codetalker::cli {

void TemplateArgs::add_to(CLI::App& sub) {
  auto* f = sub.add_option("--template", file, "Neutral face: .ply/.obj mesh or .npy of shape (V,3) or (V*3,)")
                ->check(CLI::ExistingFile);
  auto* t = sub.add_option("--templates", templates, "templates.pkl (with --subject)")->check(CLI::ExistingFile);
  sub.add_option("--subject", subject, "Subject key in --templates");
  f->excludes(t);
}

std::vector<float> TemplateArgs::load() const {
  if (!file.empty()) {
    if (std::filesystem::path(file).extension() == ".npy") {
      io::Array a = io::read_npy(file);
      if (!(a.ndim() == 1 && a.shape[0] % 3 == 0) && !(a.ndim() == 2 && a.shape[1] == 3))
        throw FormatError(file, "template must have shape (V, 3) or (V*3,), got " + a.shape_str());
      return a.to_floats();
    }
    return io::read_mesh(file).vertices;
  }
  if (templates.empty()) throw Error("give the neutral face: --template FILE or --templates T.pkl --subject S");
  if (subject.empty()) throw Error("--templates needs --subject");
  auto all = io::pickle::load_array_dict(templates);
  auto it = all.find(subject);
  if (it == all.end()) {
    std::string keys;
    for (auto& kv : all) keys += (keys.empty() ? "" : ", ") + kv.first;
    throw FormatError(templates, "no subject '" + subject + "' (has: " + keys + ")");
  }
  return it->second.to_floats();
}

std::vector<int32_t> TemplateArgs::faces() const {
  if (file.empty() || std::filesystem::path(file).extension() == ".npy") return {};
  return io::read_mesh(file).faces;
}

}  // namespace codetalker::cli
