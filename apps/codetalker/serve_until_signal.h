// `serve` and `study serve` run until SIGINT or SIGTERM. The signal handler only sets a
// flag (all a handler may safely do: stopping a server takes locks and joins threads);
// this thread sees it and stops the server, which lets the requests in flight finish.
#pragma once

#include <atomic>
#include <chrono>
#include <csignal>
#include <thread>

namespace codetalker::cli {

inline std::atomic<bool>& stop_requested() {
  static std::atomic<bool> flag{false};
  return flag;
}

extern "C" inline void on_stop_signal(int) { stop_requested() = true; }

// `server`: anything with start() (serving on its own threads) and stop().
template <typename Server>
void serve_until_signal(Server& server) {
  static_assert(std::atomic<bool>::is_always_lock_free, "a signal handler may only touch lock-free atomics");
  stop_requested() = false;
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  server.start();
  while (!stop_requested()) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  server.stop();
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
}

}  // namespace codetalker::cli
