#include "character_args.h"

namespace codetalker::cli {

CLI::Option* CharacterArgs::add_to(CLI::App& sub, const std::string& flag, const std::string& help) {
  CLI::Option* r = sub.add_option(flag, rig, help)->check(CLI::ExistingFile);
  sub.add_option(flag + "-mesh", rig_mesh, "Mesh of the rig, by name or index (default: most morph targets)")->needs(r);
  sub.add_option("--fit", fit, "A FIT of the template onto the rig's mesh (default: fitted once, cached beside the rig)")
      ->check(CLI::ExistingFile)
      ->needs(r);
  return r;
}

character::CharacterOptions CharacterArgs::options(bool quiet) const {
  character::CharacterOptions o;
  o.rig = rig;
  o.rig_mesh = rig_mesh;
  o.fit = fit;
  o.quiet = quiet;
  return o;
}

}  // namespace codetalker::cli
