// The tables of `codetalker ablate`: OUT/<table>.{md,csv} with the supplement's published
// numbers beside ours where they apply, and the codebook study's plots.
#include "ablation_tables.h"

#include <cmath>
#include <filesystem>
#include <map>
#include <sstream>

#include "codetalker/eval/codebook.h"
#include "codetalker/eval/format.h"
#include "codetalker/eval/metrics.h"
#include "codetalker/eval/plot.h"
#include "codetalker/io/file.h"

namespace fs = std::filesystem;

namespace codetalker::experiments {

namespace {

std::string fmt(double v, const char* f = "%.4f") {
  return std::isfinite(v) ? eval::format_number(f, v) : "nan";
}

std::string first_line(const std::string& s, size_t max = 240) {
  std::string l = s.substr(0, s.find('\n'));
  if (l.size() > max) l = l.substr(0, max - 3) + "...";
  return l;
}

// Units of the tables (docs/ABLATIONS.md): values are raw dataset units scaled by these.
constexpr double kLveScale = 1e4, kFddScale = 1e5, kMveScale = 1e3, kReconScale = 1e5;
const char* const kLveHead = "LVE (×10⁻⁴ mm)";
const char* const kFddHead = "FDD (×10⁻⁵ mm)";
const char* const kMveHead = "MVE (×10⁻³ mm)";
const char* const kReconL1Head = "recon L1 (×10⁻⁵ mm)";
const char* const kReconL2Head = "recon vertex L2 (×10⁻⁵ mm)";


struct Published {
  std::string head;
  std::map<std::string, std::string> by_plan;
};

// The supplement's numbers for the datasets they were measured on.
Published published(AblationTable t, const std::string& dataset) {
  Published p;
  if (t == AblationTable::Table2 && dataset == "vocaset")
    p = {"published recon (×10⁻⁵ mm, VOCA-Test)", {{"no_in", "0.12"}, {"base", "0.08"}}};
  if (t == AblationTable::Table2 && dataset == "BIWI")
    p = {"published recon (×10⁻⁵ mm, BIWI-Test-A)", {{"no_in", "3.27"}, {"base", "2.83"}}};
  if (t == AblationTable::Table3 && dataset == "BIWI")
    p = {"published LVE (×10⁻⁴ mm, BIWI-Test-A)",
         {{"ce", "9.6356"}, {"ce_reg", "5.1138"}, {"ce_reg_motion", "5.0254"}, {"base", "4.7914"}}};
  return p;
}

}  // namespace

// "degenerate" when a stage's outputs do not move (eval::motionless): a still face scores
// plausible-looking numbers that measure nothing.
std::string still_note(const StageOutcome& s, const char* what) {
  const auto p = s.metrics.find("pred_frame_change"), g = s.metrics.find("gt_frame_change");
  if (p == s.metrics.end() || g == s.metrics.end() || !eval::motionless(p->second, g->second)) return "";
  return std::string("degenerate (") + what + "): the outputs do not move (mean frame-to-frame change " +
         fmt(p->second, "%.2e") + ", the ground truth's " + fmt(g->second, "%.2e") + ")";
}

namespace {

std::string status_of(const VariantResult& r) {
  if (r.stage1.state == "failed") return "failed (stage I): " + r.stage1.error;
  if (r.stage2.state == "failed") return "failed (stage II): " + r.stage2.error;
  if (!r.degenerate.empty()) return r.degenerate;
  if (r.stage2.state == "skipped") return "ok; no stage II: " + r.stage2.error;
  return "ok";
}

std::string metric(const StageOutcome& s, const char* key, double scale, const char* f = "%.4f") {
  if (s.state == "failed" || s.state == "skipped" || s.state.empty()) return "";
  auto it = s.metrics.find(key);
  return it == s.metrics.end() ? "" : fmt(it->second * scale, f);
}

void write_markdown(const std::string& path, const std::string& title, const std::string& notes,
                    const std::vector<std::string>& head, const std::vector<std::vector<std::string>>& rows) {
  std::ostringstream o;
  o << "# " << title << "\n\n" << notes << "\n\n|";
  for (const auto& h : head) o << " " << h << " |";
  o << "\n|";
  for (size_t i = 0; i < head.size(); ++i) o << "---|";
  o << "\n";
  for (const auto& r : rows) {
    o << "|";
    for (const auto& c : r) {
      std::string cell = c.empty() ? "—" : first_line(c);
      std::string esc;
      for (char ch : cell) esc += ch == '|' ? std::string("\\|") : std::string(1, ch);
      o << " " << esc << " |";
    }
    o << "\n";
  }
  const std::string s = o.str();
  io::write_file_atomic(path, s.data(), s.size());
}

}  // namespace

std::vector<std::string> write_ablation_table(const AblationOptions& o_, AblationTable t,
                                              const std::vector<VariantResult>& rows, const StageTwoValue& stage2_value) {
  const fs::path out(o_.out);
  const std::string name = table_name(t);
  const Published pub = published(t, o_.dataset);
  std::vector<std::string> head;
  std::vector<std::vector<std::string>> cells;
  std::string title, notes;
  const std::string where = "dataset " + o_.dataset + " (" + fs::absolute(o_.data_root).lexically_normal().string() + "), test split" +
                            (o_.dataset == "BIWI" ? " = BIWI-Test-A (training subjects, sentences 37-40)" : "") +
                            (o_.quick ? "; --quick (tiny sizes, few steps)" : "");
  const std::string units =
      "Units as the paper: raw values in the data's units (metres for VOCASET/BIWI) times the stated power "
      "of ten. Recon L1 = mean |recon - gt| per coordinate, vertex L2 = mean per-vertex distance (as `eval "
      "--recon`); LVE/FDD/MVE as `eval` (docs/EVALUATION.md), over every prediction of the test split (unseen subjects: "
      "one per training-subject condition).";
  if (t == AblationTable::Table2) {
    title = "Table 2: stage I with and without InstanceNorm";
    head = {"variant", "InstanceNorm", kReconL1Head, kReconL2Head, kLveHead, kFddHead, kMveHead};
    if (!pub.head.empty()) head.push_back(pub.head);
    head.insert(head.end(), {"run", "status"});
    for (const auto& r : rows) {
      std::vector<std::string> c = {r.label, r.params.count("InstanceNorm") ? r.params.at("InstanceNorm") : "",
                                    metric(r.stage1, "recon_l1", kReconScale), metric(r.stage1, "recon_vertex_l2", kReconScale),
                                    metric(r.stage2, "lve", kLveScale), metric(r.stage2, "fdd", kFddScale),
                                    metric(r.stage2, "mve", kMveScale)};
      if (!pub.head.empty()) c.push_back(pub.by_plan.count(r.name) ? pub.by_plan.at(r.name) : "");
      c.push_back(r.name);
      c.push_back(status_of(r));
      cells.push_back(c);
    }
  } else if (t == AblationTable::Table3) {
    title = "Table 3: CodeTalker against the cross-entropy decoder";
    head = {"variant", "decoder", "ce_weight", "reg_weight", "motion_weight", kLveHead, kFddHead, kMveHead};
    if (!pub.head.empty()) head.push_back(pub.head);
    head.insert(head.end(), {"run", "status"});
    for (const auto& r : rows) {
      // The weights as the run used them (CodeTalker: the config's LOSS.reg_weight / motion_weight).
      auto param = [&](const char* k, const std::string& def) { return r.params.count(k) ? r.params.at(k) : def; };
      const std::string decoder = param("decoder", "regression");
      std::vector<std::string> c = {r.label,
                                    decoder,
                                    decoder == "ce" ? param("ce_weight", "") : "",
                                    param("reg_weight", fmt(stage2_value(r.name, "reg_weight", 1.0), "%g")),
                                    param("motion_weight", fmt(stage2_value(r.name, "motion_weight", 1.0), "%g")),
                                    metric(r.stage2, "lve", kLveScale),
                                    metric(r.stage2, "fdd", kFddScale),
                                    metric(r.stage2, "mve", kMveScale)};
      if (!pub.head.empty()) c.push_back(pub.by_plan.count(r.name) ? pub.by_plan.at(r.name) : "");
      c.push_back(r.name);
      c.push_back(status_of(r));
      cells.push_back(c);
    }
  } else {
    title = "Codebook study: P (quant_factor), H (face_quan_num), N (n_embed)";
    head = {"#", "variant", "P", "H", "N", "C", kReconL1Head, kReconL2Head, "perplexity (train)",
            "codes used (train)", kLveHead, kFddHead, "run", "status"};
    int i = 0;
    for (const auto& r : rows) {
      std::string used;
      if (!metric(r.stage1, "codes_used", 1).empty())
        used = fmt(r.stage1.metrics.at("codes_used"), "%.0f") + "/" + r.params.at("N");
      cells.push_back({std::to_string(++i), r.label, r.params.at("P"), r.params.at("H"), r.params.at("N"),
                       r.params.at("C"), metric(r.stage1, "recon_l1", kReconScale),
                       metric(r.stage1, "recon_vertex_l2", kReconScale), metric(r.stage1, "perplexity", 1, "%.1f"), used,
                       metric(r.stage2, "lve", kLveScale), metric(r.stage2, "fdd", kFddScale), r.name, status_of(r)});
    }
  }
  notes = where + ".\n\n" + units + (t == AblationTable::Codebook
                                         ? " Perplexity = exp(entropy) of the code histogram over the training split "
                                           "(of N; the released quantizer's formula); C = zquant_dim (VOCASET-style "
                                           "stage I: H * C = hidden_size)."
                                         : "");
  std::vector<std::string> files;
  const std::string md = (out / (name + ".md")).string(), csv = (out / (name + ".csv")).string();
  write_markdown(md, title, notes, head, cells);
  eval::write_csv(csv, head, cells);
  files = {md, csv};
  if (t == AblationTable::Codebook) {
    // Error and usage against the row number of the table.
    eval::LinePlot err, use;
    // Both errors as % of row 1's (the config's point): one axis shows how each variant
    // moves them (reconstruction and LVE differ by orders of magnitude in raw units).
    err.title = "Codebook study: error relative to the config's point (x = row # of codebook.md)";
    err.xlabel = "variant (row #)";
    err.ylabel = "% of row 1";
    use.title = "Codebook study: code usage over the training split (x = row # of codebook.md)";
    use.xlabel = "variant (row #)";
    use.ylabel = "% of N";
    eval::Series rec{"recon L1", {}, {}}, lve{"stage-II LVE", {}, {}};
    eval::Series ppl{"perplexity / N (%)", {}, {}}, usd{"codes used / N (%)", {}, {}};
    for (size_t k = 0; k < rows.size(); ++k) {
      const auto& r = rows[k];
      const double x = double(k + 1);
      auto get = [](const StageOutcome& s, const char* key, double& v) {
        auto it = s.metrics.find(key);
        if (s.state == "failed" || it == s.metrics.end() || !std::isfinite(it->second)) return false;
        v = it->second;
        return true;
      };
      double v = 0, n = 0;
      if (get(r.stage1, "recon_l1", v)) rec.x.push_back(x), rec.y.push_back(v * kReconScale);
      if (get(r.stage2, "lve", v)) lve.x.push_back(x), lve.y.push_back(v * kLveScale);
      if (get(r.stage1, "n_embed", n) && n > 0) {
        if (get(r.stage1, "perplexity", v)) ppl.x.push_back(x), ppl.y.push_back(100 * v / n);
        if (get(r.stage1, "codes_used", v)) usd.x.push_back(x), usd.y.push_back(100 * v / n);
      }
    }
    for (auto* s : {&rec, &lve}) {
      if (s->x.empty() || s->x.front() != 1.0 || s->y.front() <= 0) continue;  // needs row 1 as the reference
      const double ref = s->y.front();
      for (double& y : s->y) y = 100 * y / ref;
      err.series.push_back(*s);
    }
    for (auto* s : {&ppl, &usd})
      if (!s->x.empty()) use.series.push_back(*s);
    for (const char* ext : {".png", ".svg"}) {
      if (!err.series.empty()) {
        const std::string f = (out / (std::string("codebook") + ext)).string();
        eval::write_line_plot(f, err);
        files.push_back(f);
      }
      if (!use.series.empty()) {
        const std::string f = (out / (std::string("codebook_usage") + ext)).string();
        eval::write_line_plot(f, use);
        files.push_back(f);
      }
    }
  }
  return files;
}

}  // namespace codetalker::experiments
