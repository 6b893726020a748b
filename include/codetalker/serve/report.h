// The user study's analysis: which participants count, and per method pair
// and question the preference for each method with a Wilson 95% interval and
// an exact two-sided binomial test; written as Markdown, CSV, JSON and a bar
// chart (PNG + SVG).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/eval/stats.h"
#include "codetalker/serve/store.h"
#include "codetalker/serve/study.h"

namespace codetalker::serve {

// The filtering rule: a participant counts when they finished and took at
// least `min_duration` seconds from start to finish.
bool participant_counts(const ParticipantRecord& p, double min_duration);

struct PreferenceRow {
  std::string method_a, method_b;  // in the order of the first study pair that compares them
  int question = 0;
  std::string question_text;
  int64_t judgements = 0, votes_a = 0, participants = 0;
  double pct_a = 0, pct_b = 0;     // percent of judgements (0 when there are none)
  eval::Interval ci_a, ci_b;       // Wilson 95% of the preference proportion
  double p_value = 1;              // exact two-sided binomial test against 50 %
};

struct StudyReport {
  std::string title;
  double min_duration = 0;
  int64_t participants_total = 0, participants_kept = 0, discarded_unfinished = 0, discarded_too_fast = 0;
  double median_duration_kept = 0;  // seconds
  std::vector<PreferenceRow> rows;  // method pairs in study order, questions in order
};

// Undoes each participant's placement (AnswerRecord::swapped) and counts the
// answers of the participants that count.
StudyReport analyse_study(const Study& study, const StudyData& data, double min_duration);

// REPORT/study.md, study.csv, study.json, study.png, study.svg (each atomic).
void write_study_report(const std::string& out_dir, const StudyReport& report);
std::string format_report_markdown(const StudyReport& report);

}  // namespace codetalker::serve
