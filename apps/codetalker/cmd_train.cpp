#include <algorithm>
#include <thread>

#include "codetalker/train/distributed.h"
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
            auto nproc = std::make_shared<int>(0);
            auto dist = std::make_shared<DistOptions>();
            sub.add_option("--nproc", *nproc,
                           "Start N local data-parallel workers (loopback); without it a worker joins the group "
                           "torchrun's environment describes (WORLD_SIZE, RANK, MASTER_ADDR, MASTER_PORT)")
                ->check(CLI::Range(1, 1024));
            sub.add_option("--backend", dist->backend, "Data-parallel backend: gloo (CPU) or nccl (CUDA)")
                ->capture_default_str();
            sub.add_option("--dist-timeout", dist->timeout_s,
                           "Seconds a worker waits for the others (rendezvous, every all-reduce) before failing")
                ->capture_default_str()
                ->check(CLI::PositiveNumber);
            return [args, nproc, dist, &g]() {
              if (*nproc > 0) {
                check_backend(*dist);
                // The same command once per worker, each with its share of the cores by default.
                const int threads =
                    g.threads > 0 ? g.threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()) / *nproc);
                std::vector<std::string> argv = {"/proc/self/exe", "--threads", std::to_string(threads)};
                if (g.quiet) argv.push_back("-q");
                argv.insert(argv.end(), {"train", "--config", args->path, "--backend", dist->backend, "--dist-timeout",
                                         std::to_string(dist->timeout_s)});
                argv.insert(argv.end(), args->overrides.begin(), args->overrides.end());
                return launch_local_workers(argv, {*nproc});
              }
              try {
                io::Config cfg = args->load();
                const std::string arch = cfg.get_string("arch");
                RunOptions run{g.quiet, Distributed::from_env(*dist)};
                if (arch.rfind("stage1", 0) == 0) {
                  train_stage1(cfg, run);
                  return 0;
                }
                if (arch == "stage2") {
                  train_stage2(cfg, run);
                  return 0;
                }
                throw Error(args->path + ": unknown arch '" + arch + "' (expected stage1_vocaset, stage1_BIWI or stage2)");
              } catch (const std::exception& e) {
                report_worker_error(e.what());
                throw;
              }
            };
          }};
}

}  // namespace codetalker::cli
