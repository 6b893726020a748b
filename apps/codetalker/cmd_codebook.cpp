#include <iostream>

#include "codetalker/data/dataset.h"
#include "codetalker/eval/codebook.h"
#include "codetalker/train/stage1.h"
#include "command.h"
#include "config_args.h"

namespace codetalker::cli {

Command codebook_command() {
  struct Args {
    ConfigArgs config;
    std::string checkpoint, split = "train", out = "codebook_usage";
  };
  return {"codebook", "Codebook usage of a stage-I model over a dataset split: perplexity, histogram (PNG/SVG/CSV)",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<Args>();
            a->config.add_to(sub);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-I checkpoint")->required()->check(CLI::ExistingFile);
            sub.add_option("--split", a->split, "train, val or test")->check(CLI::IsMember({"train", "val", "test"}));
            sub.add_option("--out", a->out, "Output prefix: PREFIX.png, PREFIX.svg, PREFIX.csv");
            return [a, &g]() {
              io::Config cfg = a->config.load();
              const data::Split split = a->split == "train" ? data::Split::Train
                                        : a->split == "val" ? data::Split::Val
                                                            : data::Split::Test;
              auto indices = collect_code_indices(cfg, a->checkpoint, split, g.quiet);
              auto usage = eval::codebook_usage(indices, cfg.get_int("n_embed"));
              eval::write_codebook_usage(a->out, usage, "codebook usage, " + a->split + " split");
              std::cout << eval::format_codebook_usage(usage) << "wrote " << a->out << ".{png,svg,csv}\n";
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
