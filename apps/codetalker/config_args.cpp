#include "config_args.h"

#include "codetalker/train/stage1.h"

namespace codetalker::cli {

void ConfigArgs::add_to(CLI::App& sub) {
  sub.add_option("--config", path, "Config in the released CodeTalker YAML layout")->required()->check(CLI::ExistingFile);
  sub.add_option("overrides", overrides, "KEY VALUE pairs overriding config keys (as the original's opts)");
}

io::Config ConfigArgs::load() const {
  io::Config cfg = io::Config::load(path);
  register_extra_keys(cfg);
  cfg.merge_overrides(overrides);
  return cfg;
}

}  // namespace codetalker::cli
