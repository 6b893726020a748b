#include <iostream>
#include <sstream>

#include "codetalker/infer/bench.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/retarget/bench.h"
#include "codetalker/rig/bench.h"
#include "codetalker/runtime.h"
#include "bench_character.h"
#include "bench_serve.h"
#include "command.h"
#include "precision_args.h"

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
            sub.add_flag("--no-bf16", [o](int64_t) { o->bf16 = false; }, kNoBf16Help);
            sub.add_flag("--int8", o->int8, kInt8Help);
            sub.add_option("--json", *json, "Also write the table as JSON");
            auto components = std::make_shared<bool>(false);
            sub.add_flag("--components", *components,
                         "Instead: stage-I autoencoder (config/{vocaset,BIWI}/stage1.yaml, 120 frames) and wav2vec2 "
                         "(2, 8, 32 s) rows");
            auto wp = std::make_shared<infer::WholeProcessOptions>();
            auto whole = std::make_shared<bool>(false);
            auto save_dir = std::make_shared<std::string>();
            sub.add_flag("--whole-process", *whole,
                         "Instead: `codetalker predict` as a child process on saved random full-size checkpoints "
                         "(wall s, peak RSS, load/predict split); clips default 2,8");
            sub.add_option("--dir", wp->dir, "--whole-process: folder for the checkpoints, clips and logs (kept, reused)")
                ->capture_default_str();
            wp->dir = "bench-whole-process";
            sub.add_option("--compare", wp->compare, "--whole-process: also run these codetalker binaries (e.g. an older build)");
            sub.add_option("--predict-mode", wp->mode, "--whole-process: predict --mode")
                ->check(CLI::IsMember({"exact", "window", "cached", "reference"}))
                ->capture_default_str();
            sub.add_option("--repeats", wp->repeats, "--whole-process: fastest of N runs per row")
                ->check(CLI::PositiveNumber)
                ->capture_default_str();
            sub.add_option("--save-random", *save_dir,
                           "Instead: only save the random full-size models of --configs as released-layout checkpoints "
                           "(+ a template) in this folder, for `codetalker predict`");
            auto sb = std::make_shared<infer::StreamBenchOptions>();
            auto stream = std::make_shared<bool>(false);
            auto stream_mode = std::make_shared<std::string>("cached");
            sub.add_flag("--stream", *stream,
                         "Instead: a stream fed each clip (default 12,60 s) in chunks; per-frame compute, RTF and the "
                         "lag of a live stream fed in real time (simulated from the measured pushes)");
            sub.add_option("--stream-chunk", sb->stream.chunk_s, "--stream: audio per push (s; default 0.1 VOCASET, 0.2 BIWI)");
            sub.add_option("--stream-lookahead", sb->stream.lookahead_s,
                           "--stream: future audio the encoder sees (s; default 0.1 VOCASET, 0.08 BIWI)");
            sub.add_option("--stream-context", sb->stream.context_s, "--stream: past audio the encoder sees (s)")
                ->capture_default_str();
            sub.add_option("--stream-mode", *stream_mode, "--stream: engine inside the loop")
                ->check(CLI::IsMember({"window", "cached"}))
                ->capture_default_str();
            auto stream_encoders = std::make_shared<std::string>("incremental");
            sub.add_option("--stream-encoder", *stream_encoders,
                           "--stream: speech encoders, comma-separated (incremental, window): one row each")
                ->capture_default_str();
            sub.add_flag("--no-stream-deviation", [sb](int64_t) { sb->deviation = false; },
                         "--stream: skip the offline cached run each clip's deviation is measured against");
            auto serve_bench = std::make_shared<ServeBenchArgs>();
            serve_bench->add_to(sub);
            auto rb = std::make_shared<retarget::BenchOptions>();
            auto retarget_bench = std::make_shared<bool>(false);
            sub.add_flag("--retarget", *retarget_bench,
                         "Instead: retarget fit time onto each --retarget-target, and apply frames/s for a "
                         "10,000-vertex target (docs/RETARGET.md)");
            sub.add_option("--retarget-source", rb->source, "--retarget: the template fitted")->capture_default_str();
            sub.add_option("--retarget-target", rb->targets,
                           "--retarget: target meshes, repeatable (default: the source x100, turned a quarter turn)");
            auto gb = std::make_shared<rig::BenchOptions>();
            auto rig_bench = std::make_shared<bool>(false);
            sub.add_flag("--rig", *rig_bench, "Instead: rig solve frames/s on each --rig-file, then `predict --rig` end to end (docs/RIG.md)");
            sub.add_option("--rig-file", gb->rigs,
                           "--rig: rigs, repeatable (default: a synthetic 52-target rig on the bundled head)");
            return [o, clips, modes, dev, json, components, wp, whole, save_dir, serve_bench, sb, stream, stream_mode,
                    stream_encoders, rb, retarget_bench, gb, rig_bench, &sub, &g]() {
              if (serve_bench->enabled) return serve_bench->run(g.quiet);
              if (*retarget_bench || *rig_bench) {
                std::cout << format_runtime_info(runtime_info());
                if (*retarget_bench) {
                  rb->quiet = g.quiet;
                  retarget::run_bench(*rb, std::cout);
                }
                if (*rig_bench) {
                  gb->quiet = g.quiet;
                  if (*retarget_bench) std::cout << "\n";
                  rig::run_bench(*gb, std::cout);
                  predict_rig_bench(gb->rigs, std::cout, g.quiet);
                }
                return 0;
              }
              if (*stream) {
                sb->configs = o->configs;
                if (sub.count("--clips")) sb->clips = parse_list<double>(*clips, "--clips");
                sb->stream.window = o->window;
                sb->stream.bf16_products = o->bf16;
                sb->stream.int8_weights = o->int8;
                sb->stream.mode = infer::parse_mode(*stream_mode);
                sb->encoders.clear();
                std::stringstream es(*stream_encoders);
                for (std::string e; std::getline(es, e, ',');) sb->encoders.push_back(infer::parse_stream_encoder(e));
                sb->quiet = g.quiet;
                sb->seed = o->seed;
                std::cout << format_runtime_info(runtime_info());
                infer::run_stream_bench(*sb, std::cout);
                return 0;
              }
              if (!save_dir->empty()) {
                for (const auto& c : o->configs) {
                  auto f = infer::save_random_model(c, *save_dir, o->seed, g.quiet);
                  std::cout << f.label << ": --config " << c << " --checkpoint " << f.stage2 << " --vqvae " << f.stage1
                            << " --template " << f.tmpl << " --condition " << f.condition << "\n";
                }
                return 0;
              }
              if (*whole) {
                wp->configs = o->configs;
                if (sub.count("--clips")) wp->clips = parse_list<double>(*clips, "--clips");
                wp->quiet = g.quiet;
                wp->seed = o->seed;
                std::cout << format_runtime_info(runtime_info());
                auto rows = infer::run_whole_process_bench(*wp, std::cout);
                if (!json->empty()) {
                  const std::string text = infer::whole_process_json(rows);
                  io::write_file_atomic(*json, text.data(), text.size());
                }
                return 0;
              }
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
