// Progress when stderr is not a terminal (a log file, CI, nohup): plain lines at the interval
// CODETALKER_PROGRESS_INTERVAL sets and the summary; nothing when quiet.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <functional>
#include <string>

#include "codetalker/io/file.h"
#include "codetalker/progress.h"
#include "test_support.h"

using namespace codetalker;

namespace {

// What `work` writes to stderr, with stderr redirected to a file (not a terminal).
std::string stderr_of(const std::function<void()>& work) {
  const std::string path = test::temp_dir("progress") + "/stderr.txt";
  std::fflush(stderr);
  const int saved = ::dup(STDERR_FILENO);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  EXPECT_GE(fd, 0);
  ::dup2(fd, STDERR_FILENO);
  ::close(fd);
  work();
  std::fflush(stderr);
  ::dup2(saved, STDERR_FILENO);
  ::close(saved);
  const std::vector<uint8_t> b = io::read_file(path);
  return std::string(b.begin(), b.end());
}

struct IntervalEnv {
  explicit IntervalEnv(const char* v) {
    if (v) ::setenv("CODETALKER_PROGRESS_INTERVAL", v, 1);
    else ::unsetenv("CODETALKER_PROGRESS_INTERVAL");
  }
  ~IntervalEnv() { ::unsetenv("CODETALKER_PROGRESS_INTERVAL"); }
};

void run_steps(bool quiet) {
  Progress p("train", 4, "steps", quiet);
  EXPECT_EQ(p.printing(), !quiet);
  EXPECT_FALSE(p.enabled());  // no live line off a terminal
  for (int i = 1; i <= 4; ++i) p.update(i, "loss 0." + std::to_string(i));
  p.note("a note");
  p.finish();
}

int count(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

}  // namespace

TEST(Progress, PlainLinesAtTheIntervalAndTheSummary) {
  IntervalEnv every_update("0");
  const std::string log = stderr_of([] { run_steps(false); });
  EXPECT_EQ(log.find('\r'), std::string::npos) << log;  // no terminal control off a terminal
  EXPECT_EQ(log.find('\033'), std::string::npos) << log;
  EXPECT_NE(log.find("train 1/4 steps  "), std::string::npos) << log;
  EXPECT_NE(log.find("train 4/4 steps  "), std::string::npos) << log;
  EXPECT_NE(log.find("steps/s  ETA "), std::string::npos) << log;
  EXPECT_NE(log.find("  loss 0.3\n"), std::string::npos) << log;
  EXPECT_NE(log.find("a note\n"), std::string::npos) << log;
  // The summary, with the last update's detail.
  EXPECT_NE(log.find("train done: 4 steps in "), std::string::npos) << log;
  EXPECT_EQ(log.substr(log.rfind("train done:")).find("loss 0.4\n") != std::string::npos, true) << log;
  EXPECT_EQ(count(log, "\n"), 4 + 1 + 1) << log;
}

TEST(Progress, DefaultIntervalPrintsTheSummaryOnly) {
  IntervalEnv unset(nullptr);
  const std::string log = stderr_of([] { run_steps(false); });  // well under 30 s
  EXPECT_EQ(log.find("train 1/4"), std::string::npos) << log;
  EXPECT_NE(log.find("train done: 4 steps in "), std::string::npos) << log;
  EXPECT_EQ(count(log, "\n"), 2) << log;  // the note and the summary
}

TEST(Progress, QuietPrintsNothing) {
  IntervalEnv every_update("0");
  EXPECT_EQ(stderr_of([] { run_steps(true); }), "");
}

TEST(Progress, UnknownTotalShowsCountAndRate) {
  IntervalEnv every_update("0");
  const std::string log = stderr_of([] {
    Progress p("predict", 0, "frames");
    p.update(7);
    p.finish();
  });
  EXPECT_NE(log.find("predict 7 frames  "), std::string::npos) << log;
  EXPECT_NE(log.find("predict done: 7 frames in "), std::string::npos) << log;
}
