#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <sstream>

#include "codetalker/eval/metrics.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/progress.h"
#include "command.h"

namespace codetalker::cli {

namespace {

std::function<void(int64_t, int64_t)> progress_printer(const char* label, bool quiet) {
  auto p = std::make_shared<Progress>(label, 0, "sequences", quiet);
  return [p](int64_t done, int64_t total) {
    p->set_total(total);
    p->update(done);
    if (done == total) p->finish();
  };
}

std::vector<std::string> split_subjects(const std::vector<std::string>& args) {
  std::vector<std::string> out;
  for (const auto& a : args) {
    std::istringstream s(a);
    std::string w;
    while (s >> w) out.push_back(w);
  }
  return out;
}

}  // namespace

Command eval_command() {
  return {"eval", "LVE / FDD / MVE of predictions against ground truth (or --recon: stage-I reconstruction error)",
          [](CLI::App& sub, const GlobalOptions& g) {
            struct Args {
              std::string pred, gt, templates, lip, upper, sentences, condition = "auto", json, dataset = "auto";
              std::vector<std::string> subjects;
              bool one_based = false, allow_missing = false, allow_length = false, recon = false, bench = false;
            };
            auto a = std::make_shared<Args>();
            sub.add_option("--pred", a->pred,
                           "Predictions: <stem>_condition_<subject>.npy (with --recon: a stage-I `test` save "
                           "folder, read from its npy/<stem>.npy)");
            sub.add_option("--gt", a->gt,
                           "Ground truth folder of <subject>_<sentence>.npy (vertices_npy/; default: the one "
                           "the test.json `codetalker test` wrote beside the predictions names)");
            sub.add_option("--templates", a->templates,
                           "templates.pkl (subject -> (V,3)) or a folder of <subject>.ply/.obj "
                           "(default: test.json's, else <gt>/../templates.pkl)");
            sub.add_option("--lip-region", a->lip,
                           "LVE lip vertices: .txt index list, .npy, or FLAME_masks.pkl:lips "
                           "(default: <gt>/../regions/lve.txt)");
            sub.add_option("--upper-region", a->upper,
                           "FDD upper-face vertices, same forms (default: <gt>/../regions/fdd.txt)");
            sub.add_flag("--one-based", a->one_based, "Region indices are 1-based (MATLAB lists)");
            sub.add_option("--subjects", a->subjects, "Subjects to evaluate, e.g. \"F2 F3 F4 M3 M4 M5\" (default: all)");
            sub.add_option("--sentences", a->sentences, "Sentence range, e.g. 37-40 (default: all)");
            sub.add_option("--condition", a->condition,
                           "auto (what `test` wrote: a training subject's own condition, every training "
                           "subject's for an unseen one), self (<stem>_condition_<own subject>), all (every "
                           "condition found), or a subject name");
            sub.add_option("--dataset", a->dataset,
                           "vocaset (ground truth is 60 fps: keep [::2]; also synth-data) | BIWI | auto (from "
                           "test.json, else the vertex count 5023/23370, else an error)");
            sub.add_flag("--allow-missing", a->allow_missing,
                         "Skip ground-truth sequences without a prediction (they are listed) instead of failing");
            sub.add_flag("--allow-length-mismatch", a->allow_length,
                         "Compare pairs more than one frame apart over the shorter length instead of failing");
            sub.add_option("--json", a->json, "Write raw values and per-sequence/subject breakdown as JSON");
            sub.add_flag("--recon", a->recon,
                         "Stage-I reconstruction error (frames compared as for predictions); "
                         "L1 = mean |pred-gt| over frames*V*3 (the training loss), "
                         "MSE = mean (pred-gt)^2 over frames*V*3, L2 = mean ||pred_v-gt_v|| over frames*V; "
                         "totals are frame-weighted over all sequences");
            sub.add_flag("--bench", a->bench, "Time the metric kernels on synthetic BIWI-sized data and exit");
            sub.footer(
                "LVE = mean over all frames of all sequences of max over lip vertices of the squared L2 distance "
                "(no sqrt); FDD = mean over sequences of s_gt - s_pred, s = mean over upper-face vertices of the "
                "population std over time of ||vertex - template||^2; MVE = mean over frames and all vertices of the "
                "L2 distance. Predictions are cut to the ground-truth length; one frame shorter is compared over its "
                "frames; more than one frame apart is an error (--allow-length-mismatch). Predictions that do not "
                "move (frame-to-frame change under 1% of the ground truth's) are flagged DEGENERATE. Table: LVE x1e-4 (BIWI) or x1e-5 "
                "(VOCASET), FDD x1e-5; JSON values are raw.");
            return [a, &g]() {
              if (a->bench) {
                std::cout << eval::bench_eval();
                return 0;
              }
              if (a->pred.empty()) throw Error("eval: --pred is required");
              int lo = 0, hi = 1 << 30;
              if (!a->sentences.empty()) eval::parse_sentence_range(a->sentences, lo, hi);
              std::vector<std::string> subjects = split_subjects(a->subjects);
              eval::Dataset ds = eval::parse_dataset(a->dataset);
              std::string json, table;
              if (a->recon) {
                eval::ReconOptions o;
                o.pred_dir = a->pred;
                o.gt_dir = a->gt;
                o.subjects = subjects;
                o.sentence_min = lo;
                o.sentence_max = hi;
                o.allow_missing = a->allow_missing;
                o.allow_length_mismatch = a->allow_length;
                o.dataset = ds;
                o.progress = progress_printer("recon", g.quiet);
                eval::ReconResult r = eval::evaluate_recon(o);
                json = eval::recon_result_json(r);
                table = eval::format_recon_table(r);
              } else {
                if (a->condition.empty())
                  throw Error("eval: --condition must be auto, self, all or a subject name");
                eval::EvalOptions o;
                o.pred_dir = a->pred;
                o.gt_dir = a->gt;
                o.templates = a->templates;
                o.lip_region = a->lip;
                o.upper_region = a->upper;
                o.one_based = a->one_based;
                o.subjects = subjects;
                o.sentence_min = lo;
                o.sentence_max = hi;
                o.condition = a->condition;
                o.allow_missing = a->allow_missing;
                o.allow_length_mismatch = a->allow_length;
                o.dataset = ds;
                o.progress = progress_printer("eval", g.quiet);
                eval::EvalResult r = eval::evaluate(o);
                json = eval::eval_result_json(r);
                table = eval::format_eval_table(r);
              }
              if (!a->json.empty()) io::write_file_atomic(a->json, json.data(), json.size());
              std::cout << table;
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
