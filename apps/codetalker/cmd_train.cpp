#include "codetalker/train/stage1.h"
#include "codetalker/train/stage2.h"
#include "codetalker/io/error.h"
#include "command.h"
#include "config_args.h"

namespace codetalker::cli {

Command train_command() {
  return {"train", "Train stage I (arch stage1_*) or stage II from a config",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto args = std::make_shared<ConfigArgs>();
            args->add_to(sub);
            return [args, &g]() {
              io::Config cfg = args->load();
              const std::string arch = cfg.get_string("arch");
              if (arch.rfind("stage1", 0) == 0) {
                train_stage1(cfg, {g.quiet});
                return 0;
              }
              if (arch == "stage2") {
                train_stage2(cfg, {g.quiet});
                return 0;
              }
              throw Error(args->path + ": unknown arch '" + arch + "' (expected stage1_vocaset, stage1_BIWI or stage2)");
            };
          }};
}

}  // namespace codetalker::cli
