#include "codetalker/serve/load_test.h"
#include "codetalker/serve/process.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <httplib.h>

#include <algorithm>
#include <cerrno>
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
  double rss_mb() const { return process_rss_mb(pid); }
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

// Attackers beside the clients: `slow` connections that trickle a header byte a second and
// `idle` ones that send nothing, 30 from each loopback address 127.0.0.2, .3, ... (a server's
// per-address cap meets them, not the clients on 127.0.0.1), reconnecting when dropped.
class HostileConnections {
 public:
  HostileConnections(int port, int slow, int idle) : port_(port) {
    for (int i = 0; i < slow + idle; ++i) fds_.push_back({-1, i < slow});
    thread_ = std::thread([this] { run(); });
  }
  ~HostileConnections() {
    stop_ = true;
    thread_.join();
    for (auto& c : fds_)
      if (c.fd >= 0) ::close(c.fd);
  }

 private:
  struct Conn {
    int fd;
    bool slow;
  };
  int connect_from(size_t index) const {
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
    if (fd < 0) return -1;
    sockaddr_in local{}, to{};
    local.sin_family = to.sin_family = AF_INET;
    local.sin_addr.s_addr = htonl(INADDR_LOOPBACK + 2 + static_cast<uint32_t>(index / 30));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    to.sin_port = htons(static_cast<uint16_t>(port_));
    if (::bind(fd, reinterpret_cast<sockaddr*>(&local), sizeof local) != 0 ||
        (::connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof to) != 0 && errno != EINPROGRESS)) {
      ::close(fd);
      return -1;
    }
    return fd;
  }
  void run() {
    static const char head[] = "GET /healthz HTTP/1.1\r\nX-Slow: ";
    while (!stop_) {
      for (size_t i = 0; i < fds_.size(); ++i) {
        Conn& c = fds_[i];
        char sink[512];
        if (c.fd >= 0 && ::recv(c.fd, sink, sizeof sink, MSG_DONTWAIT) == 0) {  // dropped by the server
          ::close(c.fd);
          c.fd = -1;
        }
        if (c.fd < 0) {
          c.fd = connect_from(i);
          if (c.fd >= 0 && c.slow) ::send(c.fd, head, sizeof head - 1, MSG_NOSIGNAL);
        } else if (c.slow) {
          ::send(c.fd, "a", 1, MSG_NOSIGNAL);
        }
      }
      for (int k = 0; k < 10 && !stop_; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  const int port_;
  std::vector<Conn> fds_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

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
  if (o.hostile_clients > 0) {
    if (!o.quiet)
      std::fprintf(stderr, "bench --serve: %d client(s) beside %d slow and %d idle connections...\n", o.hostile_clients,
                   o.slow, o.idle);
    HostileConnections attack(server.port, o.slow, o.idle);
    std::this_thread::sleep_for(std::chrono::seconds(2));  // let them connect
    LoadLevel L = run_level(server.port, o.query, body, o.hostile_clients, o.requests_per_level, o.max_seconds_per_level);
    L.slow = o.slow;
    L.idle = o.idle;
    r.levels.push_back(L);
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
    char who[96];
    if (L.slow || L.idle) std::snprintf(who, sizeof who, "%d + %d slow + %d idle", L.clients, L.slow, L.idle);
    else std::snprintf(who, sizeof who, "%d", L.clients);
    std::snprintf(line, sizeof line, "| %s | %d | %d | %d | %d | %.1f | %.2f | %.0f | %.0f |\n", who, L.requests,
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
