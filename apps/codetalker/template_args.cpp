#include "template_args.h"

#include <filesystem>

#include "codetalker/codetalker.h"

namespace codetalker::cli {

void TemplateArgs::add_to(CLI::App& sub) {
  auto* f = sub.add_option("--template", file, "Neutral face: .ply/.obj mesh or .npy of shape (V,3) or (V*3,)")
                ->check(CLI::ExistingFile);
  auto* t = sub.add_option("--templates", templates, "templates.pkl (with --subject)")->check(CLI::ExistingFile);
  sub.add_option("--subject", subject, "Subject key in --templates");
  f->excludes(t);
}

std::vector<float> TemplateArgs::load() const {
  if (!file.empty()) return load_face(file).vertices;
  if (templates.empty()) throw Error("give the neutral face: --template FILE or --templates T.pkl --subject S");
  if (subject.empty()) throw Error("--templates needs --subject");
  return load_face(templates, subject).vertices;
}

std::vector<float> TemplateArgs::load(int64_t vertices) const {
  std::vector<float> v = load();
  if (int64_t(v.size()) != 3 * vertices)
    throw FormatError(file.empty() ? templates + " (subject " + subject + ")" : file,
                      "the face has " + std::to_string(v.size() / 3) + " vertices, the model expects " +
                          std::to_string(vertices));
  return v;
}

std::vector<int32_t> TemplateArgs::faces() const {
  if (file.empty() || std::filesystem::path(file).extension() == ".npy") return {};
  return load_face(file).faces;
}

}  // namespace codetalker::cli
