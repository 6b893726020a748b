#include <iostream>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"
#include "command.h"

namespace codetalker::cli {

Command prepare_command() {
  return {"prepare", "Build vertices_npy/, wav/ and templates.pkl from the raw VOCASET or BIWI release",
          [](CLI::App& sub, const GlobalOptions& g) {
            struct Args {
              std::string dataset, raw, out, dtype = "f4";
              bool force = false, allow_gaps = false, allow_incomplete = false, normalise_templates = false,
                   bench = false;
            };
            auto a = std::make_shared<Args>();
            sub.add_option("dataset", a->dataset, "vocaset or biwi")->required()->check(CLI::IsMember({"vocaset", "biwi"}));
            sub.add_option("--raw", a->raw, "folder of the raw release (VOCASET: data_verts.npy, *.pkl; BIWI: faces/, rigid_scans/, videos/)");
            sub.add_option("--out", a->out, "output dataset root (created; finished sequences are skipped)");
            sub.add_flag("--force", a->force, "rewrite sequences that are already finished");
            sub.add_flag("--allow-gaps", a->allow_gaps, "write sequences with missing frame numbers (as a warning)");
            sub.add_flag("--allow-incomplete", a->allow_incomplete, "exit 0 even when some sequences failed");
            sub.add_flag("--normalise-templates", a->normalise_templates,
                         "VOCASET: rewrite templates.pkl as protocol-2 (V,3) arrays instead of copying it");
            sub.add_option("--dtype", a->dtype, "BIWI vertices_npy dtype")->check(CLI::IsMember({"f4", "f8"}));
            sub.add_flag("--bench", a->bench, "prepare a synthetic raw set in --out (or a temp folder) and print timings");
            return [a, &g]() {
              if (a->bench) {
                const std::string dir = a->out.empty() ? "/tmp/codetalker_bench_prepare_" + a->dataset : a->out;
                std::cout << data::bench_prepare(a->dataset, dir);
                return 0;
              }
              if (a->raw.empty() || a->out.empty()) throw Error("prepare: --raw and --out are required");
              data::PrepareOptions o;
              o.quiet = g.quiet;
              o.force = a->force;
              o.allow_gaps = a->allow_gaps;
              o.normalise_templates = a->normalise_templates;
              o.biwi_vertex_dtype = a->dtype == "f8" ? io::DType::F64 : io::DType::F32;
              const data::PrepareReport r = a->dataset == "vocaset" ? data::prepare_vocaset(a->raw, a->out, o)
                                                                    : data::prepare_biwi(a->raw, a->out, o);
              std::cout << r.summary();
              if (r.errors() > 0 && !a->allow_incomplete) {
                std::cerr << "codetalker prepare: " << r.errors()
                          << " problem(s); the other sequences were written. Fix the inputs and rerun to resume "
                             "(or pass --allow-incomplete).\n";
                return 1;
              }
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
