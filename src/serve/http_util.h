// What both web servers (`study serve`, `serve`) share on top of cpp-httplib:
// a bounded connection pool, JSON replies, MIME types, security headers, and
// bind/start/stop. Private to src/serve (httplib is not part of the public API).
#pragma once

#include <httplib.h>
#include <nlohmann/json.hpp>

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace codetalker::serve {

// httplib's ThreadPool queues without bound; this one holds at most
// `max_queued` connections: when full, enqueue() (called by the accept loop)
// waits, so further connections wait in the kernel's listen backlog.
class BoundedPool : public httplib::TaskQueue {
 public:
  BoundedPool(int threads, int max_queued);
  void enqueue(std::function<void()> fn) override;
  void shutdown() override;

 private:
  void work();
  size_t max_queued_;
  std::vector<std::thread> workers_;
  std::deque<std::function<void()>> jobs_;
  std::mutex mutex_;
  std::condition_variable ready_, space_;
  bool shutdown_ = false;
};

const char* mime_of(const std::string& name);
void send_json(httplib::Response& res, int status, const nlohmann::json& body);
void send_error(httplib::Response& res, int status, const std::string& message);

struct HttpLimits {
  int threads = 8, max_queued = 64;
  size_t max_body = 16 * 1024;
  int read_timeout_s = 10, write_timeout_s = 30, keep_alive_s = 5;
  std::vector<std::string> methods = {"GET", "HEAD", "POST"};  // others: 405
  // Called first for every routed request (e.g. to start a latency clock).
  std::function<void(const httplib::Request&)> on_request;
  std::string content_security_policy =
      "default-src 'self'; media-src 'self'; object-src 'none'; frame-ancestors 'none'";
};

// Pool, timeouts, body limit, SO_REUSEADDR only (httplib's default SO_REUSEPORT would let a second
// server share the port and take half the requests), security headers, 405 for other methods,
// JSON bodies for httplib's own errors (404, 413, ...).
void configure_server(httplib::Server& http, const HttpLimits& limits);

struct EmbeddedFile;
// GET routes for embedded files: index.html at "/", every other file at "/<name>";
// `edit` (optional) may rewrite a file's text once, at registration.
void serve_embedded(httplib::Server& http, const std::vector<EmbeddedFile>& files,
                    const std::function<std::string(const std::string& name, std::string body)>& edit = {});

// Owns the listening thread of one httplib::Server. `who` prefixes error messages.
class HttpListener {
 public:
  HttpListener(httplib::Server& http, std::string who) : http_(http), who_(std::move(who)) {}
  ~HttpListener() { stop(); }
  int bind(const std::string& host, int port);  // port 0 = any free port; Error when taken
  void run();                                   // serves until stop()
  int start();                                  // run() on a background thread; returns the port
  void stop();
  int port() const { return port_; }

 private:
  httplib::Server& http_;
  std::string who_;
  std::thread thread_;
  int port_ = -1;
};

}  // namespace codetalker::serve
