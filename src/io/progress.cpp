#include "codetalker/progress.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>

namespace codetalker {

std::string format_duration(double s) {
  if (s < 0) s = 0;
  const long t = static_cast<long>(s + 0.5);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else if (t >= 60) std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%lds", t);
  return buf;
}

namespace {

// CODETALKER_PROGRESS_INTERVAL: seconds between plain lines (tests use 0: every update).
double plain_interval_s() {
  const char* v = std::getenv("CODETALKER_PROGRESS_INTERVAL");
  if (!v || !*v) return 30.0;
  char* end = nullptr;
  const double s = std::strtod(v, &end);
  return end != v && s >= 0 ? s : 30.0;
}

}  // namespace

Progress::Progress(std::string label, int64_t total, std::string unit, bool quiet)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total),
      mode_(quiet ? Mode::Off : ::isatty(STDERR_FILENO) ? Mode::Live : Mode::Plain), interval_s_(plain_interval_s()),
      start_(std::chrono::steady_clock::now()), last_(start_) {}

Progress::~Progress() {
  if (mode_ == Mode::Live && !finished_) std::fputc('\n', stderr);
}

double Progress::elapsed_seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

std::string Progress::line(int64_t done, const std::string& detail) const {
  const double el = elapsed_seconds(), rate = el > 0 ? done / el : 0.0;
  char buf[256];
  if (total_ > 0) {
    const double eta = rate > 0 && total_ > done ? (total_ - done) / rate : 0.0;
    std::snprintf(buf, sizeof buf, "%s %lld/%lld %s  %.1f %s/s  ETA %s", label_.c_str(), static_cast<long long>(done),
                  static_cast<long long>(total_), unit_.c_str(), rate, unit_.c_str(), format_duration(eta).c_str());
  } else {
    std::snprintf(buf, sizeof buf, "%s %lld %s  %.1f %s/s", label_.c_str(), static_cast<long long>(done),
                  unit_.c_str(), rate, unit_.c_str());
  }
  return detail.empty() ? std::string(buf) : std::string(buf) + "  " + detail;
}

void Progress::update(int64_t done, const std::string& detail) {
  done_ = done;
  if (!detail.empty()) detail_ = detail;
  if (mode_ == Mode::Off) return;
  const auto now = std::chrono::steady_clock::now();
  if (mode_ == Mode::Live) {
    if (done < total_ && now - last_ < std::chrono::milliseconds(100)) return;  // keep the terminal calm
    last_ = now;
    std::fprintf(stderr, "\r\033[K%s", line(done, detail).c_str());
  } else {
    if (std::chrono::duration<double>(now - last_).count() < interval_s_) return;
    last_ = now;
    std::fprintf(stderr, "%s\n", line(done, detail).c_str());
  }
  std::fflush(stderr);
}

void Progress::note(const std::string& text) const {
  if (mode_ == Mode::Off) return;
  std::fprintf(stderr, mode_ == Mode::Live ? "\r\033[K%s\n" : "%s\n", text.c_str());
  std::fflush(stderr);
}

void Progress::finish(const std::string& detail) {
  if (mode_ == Mode::Off || finished_) return;
  finished_ = true;
  const int64_t done = done_ > 0 ? done_ : total_;
  const double el = elapsed_seconds();
  const std::string& d = detail.empty() ? detail_ : detail;
  std::fprintf(stderr, "%s%s done: %lld %s in %s (%.1f %s/s)%s%s\n", mode_ == Mode::Live ? "\r\033[K" : "",
               label_.c_str(), static_cast<long long>(done), unit_.c_str(), format_duration(el).c_str(),
               el > 0 ? done / el : 0.0, unit_.c_str(), d.empty() ? "" : "  ", d.c_str());
  std::fflush(stderr);
}

}  // namespace codetalker
