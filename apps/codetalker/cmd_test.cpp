#include <cstdio>

#include "codetalker/train/stage1.h"
#include "codetalker/train/stage2.h"
#include "codetalker/io/error.h"
#include "command.h"
#include "config_args.h"

namespace codetalker::cli {

Command test_command() {
  return {"test", "Run a trained model over the test split (stage I reconstructions, stage II predictions)",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto args = std::make_shared<ConfigArgs>();
            args->add_to(sub);
            return [args, &g]() {
              io::Config cfg = args->load();
              const std::string arch = cfg.get_string("arch");
              if (arch == "stage2") {
                const int64_t n = test_stage2(cfg, {g.quiet});
                std::printf("wrote %lld predictions to %s\n", static_cast<long long>(n), cfg.get_string("save_folder").c_str());
                return 0;
              }
              if (arch.rfind("stage1", 0) != 0)
                throw Error(args->path + ": unknown arch '" + arch + "' (expected stage1_vocaset, stage1_BIWI or stage2)");
              ReconstructionReport r = test_stage1(cfg, {g.quiet});
              std::printf("test split: %lld sequences, %lld frames\n", static_cast<long long>(r.sequences),
                          static_cast<long long>(r.frames));
              std::printf("reconstruction error: L1 %.6e (mean |d| per coordinate, the training loss), "
                          "MSE %.6e (mean d^2 per coordinate), vertex L2 %.6e (mean per-vertex distance)\n",
                          r.l1, r.mse, r.vertex_l2);
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
