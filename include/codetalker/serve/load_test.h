// The load test of `codetalker bench --serve`: starts `codetalker serve` as a child process
// on a loopback port, sends bounded rounds of POST /v1/animate from 1, 4, 16 concurrent
// clients, then 4 clients beside slowloris and idle connections, and reads the server's RSS
// before and after a long run of requests.
#pragma once

#include <string>
#include <vector>

namespace codetalker::serve {

struct LoadTestOptions {
  std::string server_exe;                 // the codetalker executable
  std::vector<std::string> server_args;   // after `serve --port 0 -q`
  std::string audio_path;                 // the clip every request sends
  std::string query = "/v1/animate";      // path and query of each request
  std::vector<int> clients = {1, 4, 16};
  int requests_per_level = 48;            // bounded in count...
  double max_seconds_per_level = 60;      // ...and in time
  // The hostile-clients level: `hostile_clients` normal clients while `slow` connections trickle
  // a header byte a second and `idle` ones stay silent (from other loopback addresses,
  // reconnecting when dropped). 0 clients = no such level.
  int hostile_clients = 4, slow = 30, idle = 200;
  int rss_requests = 1000;                // the leak check (0 = none)
  double rss_max_seconds = 600;
  bool quiet = false;                     // no progress on stderr
};

struct LoadLevel {
  int clients = 0;
  int slow = 0, idle = 0;  // hostile connections held beside the clients
  int requests = 0, ok = 0, refused = 0, failed = 0;  // refused = 429
  double seconds = 0, requests_per_s = 0, p50_ms = 0, p99_ms = 0;
};

struct LoadTestResult {
  std::vector<LoadLevel> levels;
  int rss_requests = 0;
  double rss_seconds = 0, rss_before_mb = 0, rss_after_mb = 0;
  int server_exit = -1;  // the server's exit status after SIGTERM (0 = clean)
};

// Throws codetalker::Error when the server does not start or the clip cannot be read.
LoadTestResult run_load_test(const LoadTestOptions& options);
std::string format_load_test(const LoadTestResult& result);

}  // namespace codetalker::serve
