// Progress lines for long work: rate and ETA on a terminal, silent otherwise.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace codetalker {

class Progress {
 public:
  // `total` units of `unit` (e.g. "frames", "steps"); enabled only when stderr
  // is a TTY and `quiet` is false.
  Progress(std::string label, int64_t total, std::string unit, bool quiet = false);
  ~Progress();
  // Advance to `done` units; `detail` is appended (e.g. "loss 0.123").
  void update(int64_t done, const std::string& detail = "");
  void step(int64_t n = 1) { update(done_ += n); }
  void finish(const std::string& detail = "");
  void set_total(int64_t total) { total_ = total; }
  bool enabled() const { return enabled_; }
  double elapsed_seconds() const;

 private:
  std::string label_, unit_;
  int64_t total_, done_ = 0;
  bool enabled_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

std::string format_duration(double seconds);  // "1h02m", "3m05s", "12s"

}  // namespace codetalker
