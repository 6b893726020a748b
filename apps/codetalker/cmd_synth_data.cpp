#include <iostream>
#include <sstream>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "command.h"

namespace codetalker::cli {

Command synth_data_command() {
  return {"synth-data", "Write a synthetic talking-face dataset (eSpeak NG speech, generated face) in the VOCASET layout",
          [](CLI::App& sub, const GlobalOptions& g) {
            struct Args {
              data::synth::SynthOptions o;
              std::string voices;
              std::string write_configs;
              bool bench = false;
              int bench_n = 10;
            };
            auto a = std::make_shared<Args>();
            sub.add_option("--out", a->o.out, "output dataset root (created; existing files are overwritten)")
                ->capture_default_str();
            sub.add_option("--subjects", a->o.subjects, "subjects: all but two train, then one val, one test")
                ->capture_default_str();
            sub.add_option("--sentences", a->o.sentences, "sentences 1..N per subject (N <= 40)")->capture_default_str();
            sub.add_option("--heldout", a->o.heldout, "held-out sentences 41.. per train subject (no split uses them)")
                ->capture_default_str();
            sub.add_option("--seed", a->o.seed, "seed for shapes, styles, voices' pitch/rate, blinks")->capture_default_str();
            sub.add_option("--voices", a->voices,
                           "comma-separated eSpeak voices, one per subject, cycled (default: en+m3,en+f3,en-us+m1,...)");
            sub.add_option("--write-configs", a->write_configs,
                           "only write stage1/stage2/demo.yaml for these options (data_root = --out) into this folder");
            sub.add_flag("--bench", a->bench, "time the phases on a few sequences (nothing written) and print a table");
            sub.add_option("--bench-sequences", a->bench_n, "sequences for --bench")->capture_default_str();
            return [a, &g]() {
              if (a->bench) {
                std::cout << data::synth::bench_synth(a->bench_n, a->o.seed);
                return 0;
              }
              a->o.quiet = g.quiet;
              std::stringstream ss(a->voices);
              for (std::string v; std::getline(ss, v, ',');)
                if (!v.empty()) a->o.voices.push_back(v);
              if (!a->write_configs.empty()) {
                data::synth::write_configs(a->o, a->write_configs);
                std::cout << "wrote " << a->write_configs << "/{stage1,stage2,demo}.yaml (data_root " << a->o.out
                          << ")\n";
                return 0;
              }
              const auto r = data::synth::write_synth_dataset(a->o);
              std::cout << r.summary();
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
