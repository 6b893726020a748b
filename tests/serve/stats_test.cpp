// Statistics of the user study report, the filtering rule and placement undo.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "codetalker/eval/plot.h"
#include "codetalker/eval/stats.h"
#include "codetalker/io/error.h"
#include "codetalker/serve/report.h"
#include "study_fixture.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using serve::Side;

TEST(StudyStats, BinomialTwoSidedExactValues) {
  // 2 * P(X <= 1) = 2 * 11 / 1024, 2 / 1024, and a tie.
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(9, 10), 0.021484375);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(1, 10), 0.021484375);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(0, 10), 0.001953125);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(10, 10), 0.001953125);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(5, 10), 1.0);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(1, 3), 1.0);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(0, 0), 1.0);
  // Exact sums of binomial coefficients (integer arithmetic, then one division).
  EXPECT_NEAR(eval::binomial_test_two_sided(7, 20), 0.26317596435546875, 1e-13);
  EXPECT_NEAR(eval::binomial_test_two_sided(60, 100), 0.05688793364098079, 1e-12);
  EXPECT_NEAR(eval::binomial_test_two_sided(520, 1000), 0.21744829320414094, 1e-11);
  // Far tail of a large study: 2 / 2^1000, no underflow on the way; symmetric.
  EXPECT_NEAR(eval::binomial_test_two_sided(0, 1000) / std::ldexp(1.0, -999), 1.0, 1e-9);
  EXPECT_DOUBLE_EQ(eval::binomial_test_two_sided(1300, 2000), eval::binomial_test_two_sided(700, 2000));
  EXPECT_THROW(eval::binomial_test_two_sided(11, 10), Error);
  EXPECT_THROW(eval::binomial_test_two_sided(-1, 10), Error);
}

TEST(StudyStats, WilsonIntervals) {
  // (p + z²/2n) / (1 + z²/n) ± z / (1 + z²/n) · sqrt(p(1-p)/n + z²/4n²), z = 1.959963984540054
  const auto a = eval::wilson_interval(9, 10);
  EXPECT_NEAR(a.lo, 0.5958499732047615, 1e-12);
  EXPECT_NEAR(a.hi, 0.9821237869049271, 1e-12);
  const auto b = eval::wilson_interval(0, 10);  // Newcombe (1998): 0 – 0.2775
  EXPECT_NEAR(b.lo, 0.0, 1e-15);
  EXPECT_NEAR(b.hi, 0.2775327998628892, 1e-12);
  const auto c = eval::wilson_interval(5, 10);
  EXPECT_NEAR(c.lo, 0.236593090512564, 1e-12);
  EXPECT_NEAR(c.hi, 0.7634069094874361, 1e-12);
  const auto d = eval::wilson_interval(60, 100);
  EXPECT_NEAR(d.lo, 0.5020025867910618, 1e-12);
  EXPECT_NEAR(d.hi, 0.6905987135675411, 1e-12);
  const auto e = eval::wilson_interval(0, 0);
  EXPECT_EQ(e.lo, 0.0);
  EXPECT_EQ(e.hi, 1.0);
  EXPECT_THROW(eval::wilson_interval(3, 2), Error);
}

TEST(StudyReport, FilteringRule) {
  serve::ParticipantRecord unfinished{1, 100.0, std::nullopt};
  serve::ParticipantRecord fast{2, 100.0, 219.5};
  serve::ParticipantRecord exact{3, 100.0, 220.0};
  serve::ParticipantRecord slow{4, 100.0, 900.0};
  EXPECT_FALSE(serve::participant_counts(unfinished, 120));
  EXPECT_FALSE(serve::participant_counts(fast, 120));
  EXPECT_TRUE(serve::participant_counts(exact, 120));
  EXPECT_TRUE(serve::participant_counts(slow, 120));
  EXPECT_TRUE(serve::participant_counts(fast, 0));
  EXPECT_FALSE(serve::participant_counts(unfinished, 0));
}

TEST(StudyReport, PlacementUndo) {
  // Not swapped: left shows a. Swapped: left shows b.
  EXPECT_EQ(serve::video_on(Side::Left, false), 0);
  EXPECT_EQ(serve::video_on(Side::Right, false), 1);
  EXPECT_EQ(serve::video_on(Side::Left, true), 1);
  EXPECT_EQ(serve::video_on(Side::Right, true), 0);
}

TEST(StudyReport, AnalysisUndoesPlacementAndFilters) {
  const std::string dir = test::temp_dir("study_analysis");
  serve::Study s = test::make_fake_study(dir, 3);
  // A pair listed the other way round (b = Alpha) counts for the same comparison.
  std::swap(s.pairs[2].a, s.pairs[2].b);
  serve::StudyData d;
  d.participants = {{1, 0, 300.0}, {2, 0, 30.0}, {3, 0, std::nullopt}, {4, 0, 200.0}};
  auto add = [&](int64_t who, const std::string& pair, int q, Side side, bool swapped) {
    d.answers.push_back({who, pair, q, side, swapped, 1.0});
  };
  // Participant 1: always picks Alpha, whatever the placement.
  add(1, "p00", 0, Side::Left, false);   // left = a = Alpha
  add(1, "p01", 0, Side::Right, true);   // swapped: right = a = Alpha
  add(1, "p02", 0, Side::Left, true);    // p02's b is Alpha; swapped: left = b = Alpha
  add(1, "p00", 1, Side::Right, false);  // question 1: Beta
  // Participant 4: Beta on p00 q0 (left while swapped = b = Beta), Alpha on p01 q0.
  add(4, "p00", 0, Side::Left, true);
  add(4, "p01", 0, Side::Left, false);
  // Participants 2 (too fast) and 3 (unfinished): ignored.
  for (int64_t who : {2, 3}) {
    add(who, "p00", 0, Side::Right, false);
    add(who, "p01", 0, Side::Right, false);
  }
  const serve::StudyReport r = serve::analyse_study(s, d, 120);
  EXPECT_EQ(r.participants_total, 4);
  EXPECT_EQ(r.participants_kept, 2);
  EXPECT_EQ(r.discarded_unfinished, 1);
  EXPECT_EQ(r.discarded_too_fast, 1);
  EXPECT_DOUBLE_EQ(r.median_duration_kept, 250.0);
  ASSERT_EQ(r.rows.size(), 2u);  // one comparison x two questions
  const auto& q0 = r.rows[0];
  EXPECT_EQ(q0.method_a, "Alpha");
  EXPECT_EQ(q0.method_b, "Beta");
  EXPECT_EQ(q0.judgements, 5);
  EXPECT_EQ(q0.votes_a, 4);
  EXPECT_EQ(q0.participants, 2);
  EXPECT_DOUBLE_EQ(q0.pct_a, 80.0);
  EXPECT_DOUBLE_EQ(q0.pct_b, 20.0);
  EXPECT_DOUBLE_EQ(q0.p_value, eval::binomial_test_two_sided(4, 5));
  EXPECT_DOUBLE_EQ(q0.ci_a.lo, eval::wilson_interval(4, 5).lo);
  const auto& q1 = r.rows[1];
  EXPECT_EQ(q1.judgements, 1);
  EXPECT_EQ(q1.votes_a, 0);
  EXPECT_EQ(q1.participants, 1);

  const std::string out = dir + "/report";
  serve::write_study_report(out, r);
  for (const char* f : {"study.md", "study.csv", "study.json", "study.png", "study.svg"})
    EXPECT_GT(std::filesystem::file_size(out + "/" + f), 100u) << f;
  std::ifstream js(out + "/study.json");
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["rows"][0]["votes_a"], 4);
  EXPECT_EQ(j["participants"]["kept"], 2);
  std::ifstream md(out + "/study.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("| Alpha | Beta | Comparing the lips"), std::string::npos) << text;
  EXPECT_NE(text.find("80.0%"), std::string::npos) << text;
}

TEST(StudyReport, PreferencePlotRefusesBadInput) {
  const std::string dir = test::temp_dir("study_plot");
  eval::PreferencePlot p;
  EXPECT_THROW(eval::write_preference_plot(dir + "/empty.png", p), Error);
  p.bars.push_back({"q", "A", "B", 120.0, 0.0, 100.0});
  EXPECT_THROW(eval::write_preference_plot(dir + "/bad.png", p), Error);
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.png"));
  p.bars[0].pct_a = 70;
  EXPECT_THROW(eval::write_preference_plot(dir + "/chart.pdf", p), Error);
  eval::write_preference_plot(dir + "/chart.svg", p);
  std::ifstream svg(dir + "/chart.svg");
  const std::string text((std::istreambuf_iterator<char>(svg)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("<svg"), std::string::npos);
}

TEST(StudyFile, RoundTripAndValidation) {
  const std::string dir = test::temp_dir("study_file");
  const serve::Study s = test::make_fake_study(dir, 2, 3);
  EXPECT_EQ(s.pairs.size(), 2u);
  EXPECT_EQ(s.max_plays, 3);
  EXPECT_EQ(s.questions, serve::default_questions());
  EXPECT_EQ(s.pairs[1].b.method, "Beta");
  EXPECT_EQ(s.pairs[1].b.video, "videos/p01_b.mp4");
  auto bad = [&](const std::string& yaml, const std::string& expect) {
    const std::string path = dir + "/bad.yaml";
    std::ofstream(path) << yaml;
    try {
      serve::load_study(path);
      ADD_FAILURE() << "accepted: " << yaml;
    } catch (const FormatError& e) {
      EXPECT_NE(std::string(e.what()).find(expect), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.yaml"), std::string::npos) << e.what();
    }
  };
  const std::string ok_a = "{method: A, video: videos/p00_a.mp4}", ok_b = "{method: B, video: videos/p00_b.mp4}";
  bad("pairs: []", "non-empty");
  bad("pairs: [{id: x, a: {method: A, video: ../study.yaml}, b: " + ok_b + "}]", "'..'");
  bad("pairs: [{id: x, a: {method: A, video: /etc/passwd}, b: " + ok_b + "}]", "relative");
  bad("pairs: [{id: x, a: {method: A, video: videos/missing.mp4}, b: " + ok_b + "}]", "no such file");
  bad("pairs: [{id: 'a/b', a: " + ok_a + ", b: " + ok_b + "}]", "must be 1-128");
  bad("pairs: [{id: x, a: " + ok_a + ", b: " + ok_b + "}, {id: x, a: " + ok_a + ", b: " + ok_b + "}]", "twice");
  bad("pairs: [{id: x, a: " + ok_a + ", b: {method: A, video: videos/p00_b.mp4}}]", "both videos are of method");
  bad("max_plays: 0\npairs: [{id: x, a: " + ok_a + ", b: " + ok_b + "}]", "max_plays");
  bad("questions: []\npairs: [{id: x, a: " + ok_a + ", b: " + ok_b + "}]", "questions");
  bad("[1, 2", "YAML");
}

}  // namespace
