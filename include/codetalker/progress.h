// Progress lines for long work. On a terminal: one live line redrawn in place (rate, ETA).
// Elsewhere (a log file, CI, nohup, SLURM): a plain line every CODETALKER_PROGRESS_INTERVAL
// seconds (default 30) with the same fields, so a long run is never silent. Both end with a
// summary line. Quiet: nothing.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace codetalker {

class Progress {
 public:
  // `total` units of `unit` (e.g. "frames", "steps"; 0 = not known yet, see set_total).
  Progress(std::string label, int64_t total, std::string unit, bool quiet = false);
  ~Progress();
  // Advance to `done` units; `detail` is appended (e.g. "loss 0.123").
  void update(int64_t done, const std::string& detail = "");
  void step(int64_t n = 1) { update(done_ + n); }
  // The summary: "<label> done: N <unit> in T (R <unit>/s)  <detail, else the last update's>".
  void finish(const std::string& detail = "");
  void set_total(int64_t total) { total_ = total; }
  // Whether the live terminal line is on (stderr a TTY, not quiet): lines printed meanwhile
  // start with "\r\033[K" to clear it.
  bool enabled() const { return mode_ == Mode::Live; }
  // Whether anything is printed (live line or plain lines).
  bool printing() const { return mode_ != Mode::Off; }
  // A line of its own (a note between updates), cleared of the live line on a terminal.
  void note(const std::string& line) const;
  double elapsed_seconds() const;

 private:
  enum class Mode { Off, Live, Plain };
  std::string line(int64_t done, const std::string& detail) const;
  std::string label_, unit_, detail_;
  int64_t total_, done_ = 0;
  Mode mode_;
  bool finished_ = false;
  double interval_s_;  // Plain: seconds between lines
  std::chrono::steady_clock::time_point start_, last_;
};

std::string format_duration(double seconds);  // "1h02m", "3m05s", "12s"

}  // namespace codetalker
