#include <cstdio>
#include <filesystem>

#include "codetalker/experiments/ablation.h"
#include "codetalker/io/error.h"
#include "checkout.h"
#include "command.h"

namespace fs = std::filesystem;

namespace codetalker::cli {

Command ablate_command() {
  struct Args {
    std::string table, data_root, dataset = "auto", config_dir, grid, out;
    int64_t epochs1 = 0, epochs2 = 0;
    bool quick = false;
    std::vector<std::string> overrides;
  };
  return {"ablate", "The supplement's experiments: Table 2 (InstanceNorm), Table 3 (CE decoder), codebook sweep",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<Args>();
            sub.add_option("--table", a->table, "2 | 3 | codebook | all")->required();
            sub.add_option("--data-root", a->data_root, "Dataset root (vertices_npy/, wav/, templates.pkl, regions/)")
                ->required();
            sub.add_option("--dataset", a->dataset,
                           "vocaset | BIWI | synth | auto (from the root's template mesh); picks config/<dataset>/ "
                           "and the published numbers shown beside ours")
                ->check(CLI::IsMember({"vocaset", "BIWI", "synth", "auto"}));
            sub.add_option("--config-dir", a->config_dir,
                           "Folder with stage1.yaml and stage2.yaml (default: config/<dataset>/ of the checkout)");
            sub.add_option("--epochs-stage1", a->epochs1, "Stage-I epochs (default: the config's)")
                ->check(CLI::PositiveNumber);
            sub.add_option("--epochs-stage2", a->epochs2, "Stage-II epochs (default: the config's)")
                ->check(CLI::PositiveNumber);
            sub.add_flag("--quick", a->quick, "Tiny sizes and a few hundred steps per stage (a smoke run)");
            sub.add_option("--grid", a->grid,
                           "Codebook grid, e.g. \"P=0,1,2 H=4,8 N=16,64\" (cartesian product; an axis left out "
                           "keeps the config's value). Default: P 0/1/2, H /2 x2, N /4 x4 around the config");
            sub.add_option("--out", a->out, "Output folder: <variant>/{stage1,stage2}/ runs and the tables")->required();
            sub.add_option("overrides", a->overrides,
                           "KEY VALUE pairs for every variant (applied to each stage config that has the key)");
            sub.footer(
                "Writes OUT/table2.{md,csv}, OUT/table3.{md,csv}, OUT/codebook.{md,csv} and OUT/codebook*.{png,svg}. "
                "Finished runs are reused, interrupted ones resumed; a failed variant is reported in its row. "
                "See docs/ABLATIONS.md.");
            return [a, &g]() {
              experiments::AblationOptions o;
              o.tables = experiments::parse_tables(a->table);
              o.data_root = a->data_root;
              o.dataset = a->dataset == "auto" ? experiments::detect_dataset(a->data_root) : a->dataset;
              fs::path dir = a->config_dir;
              if (dir.empty()) {
                const std::string rel = "config/" + o.dataset + "/stage1.yaml";
                const fs::path root = checkout_root_with(rel);
                if (root.empty()) throw Error("ablate: " + rel + " not found; pass --config-dir");
                dir = root / "config" / o.dataset;
              }
              o.stage1_config = (dir / "stage1.yaml").string();
              o.stage2_config = (dir / "stage2.yaml").string();
              o.out = a->out;
              o.epochs_stage1 = a->epochs1;
              o.epochs_stage2 = a->epochs2;
              o.quick = a->quick;
              o.grid = a->grid;
              o.overrides = a->overrides;
              o.quiet = g.quiet;
              const experiments::AblationReport r = experiments::run_ablation(o);
              for (const auto& t : r.tables) {
                for (const auto& row : t.rows)
                  if (row.failed())
                    std::fprintf(stderr, "%s: variant %s failed: %s\n", experiments::table_name(t.table),
                                 row.name.c_str(),
                                 (row.stage1.state == "failed" ? row.stage1.error : row.stage2.error).c_str());
                  else if (!row.degenerate.empty())
                    std::fprintf(stderr, "%s: variant %s is %s\n", experiments::table_name(t.table), row.name.c_str(),
                                 row.degenerate.c_str());
                for (const auto& f : t.files) std::printf("wrote %s\n", f.c_str());
              }
              return r.failed_variants ? 1 : 0;
            };
          }};
}

}  // namespace codetalker::cli
