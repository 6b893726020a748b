#include <iostream>
#include <sstream>

#include "codetalker/infer/bench.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/runtime.h"
#include "bench_serve.h"
#include "command.h"

namespace codetalker::cli {

namespace {

template <typename T>
std::vector<T> parse_list(const std::string& s, const char* flag) {
  std::vector<T> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::istringstream is(item);
    T v{};
    if (!(is >> v) || v <= 0) throw Error(std::string(flag) + ": '" + item + "' is not a positive number");
    out.push_back(v);
  }
  return out;
}

}  // namespace

Command bench_command() {
  return {"bench",
          "Time the inference engine (reference / exact / window / cached) on random full-size models",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto o = std::make_shared<infer::BenchOptions>();
            auto clips = std::make_shared<std::string>("2,4,8,16,60");
            auto modes = std::make_shared<std::string>("reference,exact,window,cached");
            auto dev = std::make_shared<std::string>();
            auto json = std::make_shared<std::string>();
            sub.footer(
                "Same process, same random weights (full-size VOCASET/BIWI configs, wav2vec2 base-960h, feat_map\n"
                "re-initialised randomly). The reference path (the released algorithm) grows with the cube of the\n"
                "clip length, so it runs only up to --reference-max seconds (default 4) and exact mode up to\n"
                "--exact-max (default 16). The default run takes about 10 minutes on 2 idle cores; quick look:\n"
                "  codetalker bench --clips 2,4 --configs config/vocaset/stage2.yaml");
            o->configs = {"config/vocaset/stage2.yaml", "config/BIWI/stage2.yaml"};
            sub.add_option("--configs", o->configs, "Stage-II configs (random weights)")->capture_default_str();
            sub.add_option("--clips", *clips, "Clip lengths in seconds, comma-separated")->capture_default_str();
            sub.add_option("--modes", *modes, "Modes, comma-separated: reference, exact, window, cached")->capture_default_str();
            sub.add_option("--reference-max", o->reference_max_s, "Longest clip for the reference path (s)")
                ->capture_default_str();
            sub.add_option("--exact-max", o->exact_max_s, "Longest clip for exact mode (s)")->capture_default_str();
            sub.add_option("--window", o->window, "Window/cached modes: stage-I frames seen inside the loop")
                ->check(CLI::PositiveNumber)
                ->capture_default_str();
            sub.add_option("--deviation", *dev, "Also report window- and cached-vs-exact deviation for these W, e.g. 8,16,32,64");
            sub.add_flag("--no-gpu", [o](int64_t) { o->gpu = false; }, "No CUDA rows even when a GPU is available");
            sub.add_option("--json", *json, "Also write the table as JSON");
            auto components = std::make_shared<bool>(false);
            sub.add_flag("--components", *components,
                         "Instead: stage-I autoencoder (config/{vocaset,BIWI}/stage1.yaml, 120 frames) and wav2vec2 "
                         "(2, 8, 32 s) rows");
            auto serve_bench = std::make_shared<ServeBenchArgs>();
            serve_bench->add_to(sub);
            return [o, clips, modes, dev, json, components, serve_bench, &g]() {
              if (serve_bench->enabled) return serve_bench->run(g.quiet);
              if (*components) {
                std::cout << format_runtime_info(runtime_info());
                infer::run_component_bench({"config/vocaset/stage1.yaml", "config/BIWI/stage1.yaml"}, {2, 8, 32}, 120,
                                           std::cout);
                return 0;
              }
              o->clips = parse_list<double>(*clips, "--clips");
              o->modes.clear();
              std::stringstream ss(*modes);
              std::string m;
              while (std::getline(ss, m, ',')) o->modes.push_back(infer::parse_mode(m));
              if (!dev->empty()) o->deviation_windows = parse_list<int64_t>(*dev, "--deviation");
              o->quiet = g.quiet;
              std::cout << format_runtime_info(runtime_info());
              auto rep = infer::run_bench(*o, std::cout);
              if (!json->empty()) {
                const std::string text = infer::bench_json(rep);
                io::write_file_atomic(*json, text.data(), text.size());
              }
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
