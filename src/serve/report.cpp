#include "codetalker/serve/report.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "codetalker/eval/format.h"
#include "codetalker/eval/plot.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace fs = std::filesystem;

namespace codetalker::serve {

bool participant_counts(const ParticipantRecord& p, double min_duration) {
  return p.finished_at.has_value() && *p.finished_at - p.started_at >= min_duration;
}

StudyReport analyse_study(const Study& study, const StudyData& data, double min_duration) {
  StudyReport r;
  r.title = study.title;
  r.min_duration = min_duration;
  r.participants_total = static_cast<int64_t>(data.participants.size());
  std::set<int64_t> kept;
  std::vector<double> durations;
  for (const auto& p : data.participants) {
    if (!p.finished_at) ++r.discarded_unfinished;
    else if (!participant_counts(p, min_duration)) ++r.discarded_too_fast;
    else {
      kept.insert(p.id);
      durations.push_back(*p.finished_at - p.started_at);
    }
  }
  r.participants_kept = static_cast<int64_t>(kept.size());
  if (!durations.empty()) {
    std::sort(durations.begin(), durations.end());
    const size_t n = durations.size();
    r.median_duration_kept = n % 2 ? durations[n / 2] : (durations[n / 2 - 1] + durations[n / 2]) / 2;
  }
  // Method pairs in study order; a study pair with the methods the other way
  // round counts for the same comparison with a and b exchanged.
  std::vector<std::pair<std::string, std::string>> comparisons;
  struct PairInfo {
    size_t comparison;
    bool flipped;
  };
  std::map<std::string, PairInfo> pair_info;
  for (const auto& sp : study.pairs) {
    size_t c = comparisons.size();
    bool flipped = false;
    for (size_t i = 0; i < comparisons.size(); ++i) {
      if (comparisons[i] == std::make_pair(sp.a.method, sp.b.method)) c = i;
      if (comparisons[i] == std::make_pair(sp.b.method, sp.a.method)) c = i, flipped = true;
    }
    if (c == comparisons.size()) comparisons.emplace_back(sp.a.method, sp.b.method);
    pair_info[sp.id] = {c, flipped};
  }
  const size_t nq = study.questions.size();
  std::vector<PreferenceRow> rows(comparisons.size() * nq);
  std::vector<std::set<int64_t>> who(rows.size());
  for (size_t c = 0; c < comparisons.size(); ++c)
    for (size_t q = 0; q < nq; ++q) {
      PreferenceRow& row = rows[c * nq + q];
      row.method_a = comparisons[c].first;
      row.method_b = comparisons[c].second;
      row.question = static_cast<int>(q);
      row.question_text = study.questions[q];
    }
  for (const auto& a : data.answers) {
    if (!kept.count(a.participant)) continue;
    auto it = pair_info.find(a.pair);
    if (it == pair_info.end() || a.question < 0 || static_cast<size_t>(a.question) >= nq) continue;
    const int video = video_on(a.side, a.swapped);  // 0 = the pair's a, 1 = b
    const bool for_a = (video == 0) != it->second.flipped;
    const size_t k = it->second.comparison * nq + static_cast<size_t>(a.question);
    rows[k].judgements += 1;
    rows[k].votes_a += for_a ? 1 : 0;
    who[k].insert(a.participant);
  }
  for (size_t k = 0; k < rows.size(); ++k) {
    PreferenceRow& row = rows[k];
    row.participants = static_cast<int64_t>(who[k].size());
    const int64_t n = row.judgements, ka = row.votes_a;
    row.pct_a = n ? 100.0 * static_cast<double>(ka) / static_cast<double>(n) : 0;
    row.pct_b = n ? 100.0 - row.pct_a : 0;
    row.ci_a = eval::wilson_interval(ka, n);
    row.ci_b = eval::wilson_interval(n - ka, n);
    row.p_value = eval::binomial_test_two_sided(ka, n);
  }
  r.rows = std::move(rows);
  return r;
}

namespace {

std::string p_text(double p) { return p < 1e-4 ? eval::format_number("%.2e", p) : eval::format_number("%.4f", p); }

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) o += c == '"' ? std::string("\"\"") : std::string(1, c);
  return o + "\"";
}

std::string md_cell(const std::string& s) {
  std::string o;
  for (char c : s) o += c == '|' ? std::string("\\|") : c == '\n' ? std::string(" ") : std::string(1, c);
  return o;
}

}  // namespace

std::string format_report_markdown(const StudyReport& r) {
  std::ostringstream o;
  o << "# User study: " << md_cell(r.title) << "\n\n";
  o << "Participants: " << r.participants_total << " started, " << r.participants_kept << " counted; "
    << r.discarded_unfinished << " did not finish and " << r.discarded_too_fast << " finished in under "
    << eval::format_number("%g", r.min_duration) << " s (discarded).";
  if (r.participants_kept) o << " Median duration of those counted: " << eval::format_number("%.0f", r.median_duration_kept) << " s.";
  o << "\n\nPreference per judgement with the Wilson 95% interval; p: exact two-sided binomial test against 50%.\n\n";
  o << "| A | B | Question | A preferred | 95% CI (A) | B preferred | 95% CI (B) | p | Participants | Judgements |\n";
  o << "|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& row : r.rows) {
    o << "| " << md_cell(row.method_a) << " | " << md_cell(row.method_b) << " | " << md_cell(row.question_text)
      << " | " << eval::format_number("%.1f%%", row.pct_a) << " | " << eval::format_number("%.1f", 100 * row.ci_a.lo) << "–"
      << eval::format_number("%.1f%%", 100 * row.ci_a.hi) << " | " << eval::format_number("%.1f%%", row.pct_b) << " | "
      << eval::format_number("%.1f", 100 * row.ci_b.lo) << "–" << eval::format_number("%.1f%%", 100 * row.ci_b.hi) << " | " << p_text(row.p_value)
      << " | " << row.participants << " | " << row.judgements << " |\n";
  }
  o << "\nChart: study.png / study.svg. Data: study.csv, study.json.\n";
  return o.str();
}

void write_study_report(const std::string& out_dir, const StudyReport& r) {
  fs::create_directories(out_dir);
  const fs::path out(out_dir);
  const std::string md = format_report_markdown(r);
  io::write_file_atomic((out / "study.md").string(), md.data(), md.size());

  std::ostringstream csv;
  csv << "method_a,method_b,question,question_text,judgements,votes_a,votes_b,pct_a,pct_b,ci_a_lo,ci_a_hi,"
         "ci_b_lo,ci_b_hi,p_value,participants\n";
  for (const auto& row : r.rows) {
    csv << csv_field(row.method_a) << ',' << csv_field(row.method_b) << ',' << row.question << ','
        << csv_field(row.question_text) << ',' << row.judgements << ',' << row.votes_a << ','
        << row.judgements - row.votes_a << ',' << eval::format_number("%.6f", row.pct_a) << ',' << eval::format_number("%.6f", row.pct_b) << ','
        << eval::format_number("%.6f", row.ci_a.lo) << ',' << eval::format_number("%.6f", row.ci_a.hi) << ',' << eval::format_number("%.6f", row.ci_b.lo) << ','
        << eval::format_number("%.6f", row.ci_b.hi) << ',' << eval::format_number("%.9g", row.p_value) << ',' << row.participants << '\n';
  }
  const std::string c = csv.str();
  io::write_file_atomic((out / "study.csv").string(), c.data(), c.size());

  nlohmann::json j;
  j["title"] = r.title;
  j["min_duration"] = r.min_duration;
  j["participants"] = {{"total", r.participants_total},
                       {"kept", r.participants_kept},
                       {"discarded_unfinished", r.discarded_unfinished},
                       {"discarded_too_fast", r.discarded_too_fast},
                       {"median_duration_kept", r.median_duration_kept}};
  j["rows"] = nlohmann::json::array();
  for (const auto& row : r.rows)
    j["rows"].push_back({{"method_a", row.method_a},
                         {"method_b", row.method_b},
                         {"question", row.question},
                         {"question_text", row.question_text},
                         {"judgements", row.judgements},
                         {"votes_a", row.votes_a},
                         {"votes_b", row.judgements - row.votes_a},
                         {"pct_a", row.pct_a},
                         {"pct_b", row.pct_b},
                         {"ci_a", {row.ci_a.lo, row.ci_a.hi}},
                         {"ci_b", {row.ci_b.lo, row.ci_b.hi}},
                         {"p_value", row.p_value},
                         {"participants", row.participants}});
  const std::string js = j.dump(2) + "\n";
  io::write_file_atomic((out / "study.json").string(), js.data(), js.size());

  eval::PreferencePlot plot;
  plot.title = "User study: preference per judgement (" + std::to_string(r.participants_kept) +
               (r.participants_kept == 1 ? " participant" : " participants") +
               "; whiskers: Wilson 95% CI of the left-hand method)";
  for (const auto& row : r.rows)
    plot.bars.push_back({row.method_a + " vs " + row.method_b + ": " + row.question_text, row.method_a,
                         row.method_b, row.judgements ? row.pct_a : 50.0, 100 * row.ci_a.lo, 100 * row.ci_a.hi});
  eval::write_preference_plot((out / "study.png").string(), plot);
  eval::write_preference_plot((out / "study.svg").string(), plot);
}

}  // namespace codetalker::serve
