#include "codetalker/serve/load_test.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::serve {

namespace {

using Clock = std::chrono::steady_clock;

// `codetalker serve --port 0 -q ARGS` with stdout on a pipe: the first line gives the port.
struct ServerProcess {
  pid_t pid = -1;
  int port = 0;
  explicit ServerProcess(const LoadTestOptions& o) {
    int out[2];
    if (::pipe(out) != 0) throw Error("bench --serve: pipe failed");
    std::vector<std::string> argv_s = {o.server_exe, "-q", "serve", "--port", "0"};
    argv_s.insert(argv_s.end(), o.server_args.begin(), o.server_args.end());
    pid = ::fork();
    if (pid < 0) throw Error("bench --serve: fork failed");
    if (pid == 0) {
      ::dup2(out[1], 1);
      ::close(out[0]);
      ::close(out[1]);
      std::vector<char*> argv;
      for (auto& s : argv_s) argv.push_back(s.data());
      argv.push_back(nullptr);
      ::execv(argv[0], argv.data());
      std::_Exit(127);
    }
    ::close(out[1]);
    std::string line;
    char c;
    while (::read(out[0], &c, 1) == 1 && c != '\n') line += c;
    ::close(out[0]);
    const size_t colon = line.rfind(':');
    if (line.rfind("listening on http://", 0) != 0 || colon == std::string::npos) {
      stop();
      throw Error("bench --serve: `" + o.server_exe + " serve` did not start (first line: '" + line + "')");
    }
    port = std::atoi(line.c_str() + colon + 1);
  }
  double rss_mb() const {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    std::string key;
    while (in >> key) {
      if (key == "VmRSS:") {
        double kb = 0;
        in >> kb;
        return kb / 1024;
      }
      in.ignore(1 << 20, '\n');
    }
    return 0;
  }
  int stop() {
    if (pid <= 0) return -1;
    ::kill(pid, SIGTERM);
    int status = 0;
    ::waitpid(pid, &status, 0);
    pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  ~ServerProcess() { stop(); }
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t k = static_cast<size_t>(std::min<double>(v.size() - 1, std::ceil(p * v.size()) - 1));
  return v[k];
}

// `clients` threads send requests until `count` were sent or `max_s` passed.
LoadLevel run_level(int port, const std::string& query, const std::string& body, int clients, int count, double max_s) {
  LoadLevel L;
  L.clients = clients;
  std::atomic<int> next{0}, ok{0}, refused{0}, failed{0};
  std::mutex m;
  std::vector<double> latencies;
  const auto start = Clock::now();
  const auto deadline = start + std::chrono::duration<double>(max_s);
  std::vector<std::thread> threads;
  for (int c = 0; c < clients; ++c)
    threads.emplace_back([&] {
      httplib::Client client("127.0.0.1", port);
      client.set_read_timeout(300, 0);
      client.set_keep_alive(true);
      while (next++ < count && Clock::now() < deadline) {
        const auto t0 = Clock::now();
        auto r = client.Post(query.c_str(), body, "audio/wav");
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        if (r && r->status == 200) {
          ++ok;
          std::lock_guard<std::mutex> lock(m);
          latencies.push_back(ms);
        } else if (r && r->status == 429) {
          ++refused;
        } else {
          ++failed;
        }
      }
    });
  for (auto& t : threads) t.join();
  L.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  L.ok = ok;
  L.refused = refused;
  L.failed = failed;
  L.requests = L.ok + L.refused + L.failed;
  L.requests_per_s = L.seconds > 0 ? L.ok / L.seconds : 0;
  L.p50_ms = percentile(latencies, 0.50);
  L.p99_ms = percentile(latencies, 0.99);
  return L;
}

}  // namespace

LoadTestResult run_load_test(const LoadTestOptions& o) {
  const std::vector<uint8_t> clip = io::read_file(o.audio_path, 64u << 20);
  const std::string body(clip.begin(), clip.end());
  ServerProcess server(o);
  LoadTestResult r;
  // one request first: the server's first animation pays one-time costs
  run_level(server.port, o.query, body, 1, 1, o.max_seconds_per_level);
  for (int clients : o.clients) {
    if (!o.quiet) std::fprintf(stderr, "bench --serve: %d client(s)...\n", clients);
    r.levels.push_back(run_level(server.port, o.query, body, clients, o.requests_per_level, o.max_seconds_per_level));
  }
  if (o.rss_requests > 0) {
    if (!o.quiet) std::fprintf(stderr, "bench --serve: %d requests for the RSS check...\n", o.rss_requests);
    r.rss_before_mb = server.rss_mb();
    const LoadLevel L = run_level(server.port, o.query, body, 4, o.rss_requests, o.rss_max_seconds);
    r.rss_requests = L.requests;
    r.rss_seconds = L.seconds;
    r.rss_after_mb = server.rss_mb();
  }
  r.server_exit = server.stop();
  return r;
}

std::string format_load_test(const LoadTestResult& r) {
  std::ostringstream out;
  char line[256];
  out << "| clients | requests | ok | 429 | failed | s | requests/s | p50 ms | p99 ms |\n"
         "|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& L : r.levels) {
    std::snprintf(line, sizeof line, "| %d | %d | %d | %d | %d | %.1f | %.2f | %.0f | %.0f |\n", L.clients, L.requests,
                  L.ok, L.refused, L.failed, L.seconds, L.requests_per_s, L.p50_ms, L.p99_ms);
    out << line;
  }
  if (r.rss_requests > 0) {
    std::snprintf(line, sizeof line, "server RSS: %.1f MB before, %.1f MB after %d more requests (%.0f s): %+.1f MB\n",
                  r.rss_before_mb, r.rss_after_mb, r.rss_requests, r.rss_seconds, r.rss_after_mb - r.rss_before_mb);
    out << line;
  }
  std::snprintf(line, sizeof line, "server exit status after SIGTERM: %d\n", r.server_exit);
  out << line;
  return out.str();
}

}  // namespace codetalker::serve
