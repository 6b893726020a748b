#include "http_util.h"

#include <algorithm>
#include <chrono>
#include <filesystem>

#include "assets.h"
#include "codetalker/io/error.h"

namespace codetalker::serve {

BoundedPool::BoundedPool(int threads, int max_queued) : max_queued_(static_cast<size_t>(max_queued)) {
  for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { work(); });
}

void BoundedPool::enqueue(std::function<void()> fn) {
  std::unique_lock<std::mutex> lock(mutex_);
  space_.wait(lock, [&] { return jobs_.size() < max_queued_ || shutdown_; });
  jobs_.push_back(std::move(fn));
  ready_.notify_one();
}

void BoundedPool::shutdown() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutdown_ = true;
  }
  ready_.notify_all();
  space_.notify_all();
  for (auto& t : workers_) t.join();
}

void BoundedPool::work() {
  for (;;) {
    std::function<void()> fn;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      ready_.wait(lock, [&] { return !jobs_.empty() || shutdown_; });
      if (jobs_.empty()) return;
      fn = std::move(jobs_.front());
      jobs_.pop_front();
      space_.notify_one();
    }
    fn();
  }
}

const char* mime_of(const std::string& name) {
  const std::string ext = std::filesystem::path(name).extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".webm") return "video/webm";
  if (ext == ".mp4" || ext == ".m4v") return "video/mp4";
  if (ext == ".glb") return "model/gltf-binary";
  if (ext == ".wav") return "audio/wav";
  return "application/octet-stream";
}

void send_json(httplib::Response& res, int status, const nlohmann::json& body) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  res.set_content(body.dump(), "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, status, nlohmann::json{{"error", message}});
}

void configure_server(httplib::Server& http, const HttpLimits& limits) {
  const std::string csp = limits.content_security_policy;
  const std::vector<std::string> methods = limits.methods;
  const auto on_request = limits.on_request;
  http.set_pre_routing_handler([csp, methods, on_request](const httplib::Request& req, httplib::Response& res) {
    if (on_request) on_request(req);
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Referrer-Policy", "no-referrer");
    res.set_header("X-Frame-Options", "DENY");
    res.set_header("Content-Security-Policy", csp);
    if (std::find(methods.begin(), methods.end(), req.method) == methods.end()) {
      send_error(res, 405, "method not allowed");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  http.set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (res.body.empty()) {
      const char* what = res.status == 404 ? "not found" : res.status == 413 ? "request body too large"
                       : res.status == 400 ? "malformed request" : "error";
      res.set_content(nlohmann::json{{"error", what}}.dump(), "application/json");
    }
  });
  const int threads = std::max(1, limits.threads), queued = std::max(1, limits.max_queued);
  http.new_task_queue = [threads, queued] { return new BoundedPool(threads, queued); };
  http.set_socket_options([](socket_t sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  http.set_payload_max_length(limits.max_body);
  http.set_read_timeout(limits.read_timeout_s, 0);
  http.set_write_timeout(limits.write_timeout_s, 0);
  http.set_keep_alive_timeout(limits.keep_alive_s);
  http.set_keep_alive_max_count(100);
}

void serve_embedded(httplib::Server& http, const std::vector<EmbeddedFile>& files,
                    const std::function<std::string(const std::string& name, std::string body)>& edit) {
  for (const EmbeddedFile& f : files) {
    const std::string name = f.name, url = name == "index.html" ? "/" : "/" + name;
    const std::string body = edit ? edit(name, std::string(f.data, f.size)) : std::string(f.data, f.size);
    const std::string mime = mime_of(name);
    http.Get(url, [body, mime](const httplib::Request&, httplib::Response& res) {
      res.set_header("Cache-Control", "no-cache");
      res.set_content(body, mime.c_str());
    });
  }
}

int HttpListener::bind(const std::string& host, int port) {
  if (port_ >= 0) return port_;
  if (port < 0 || port > 65535) throw Error(who_ + ": --port must be 0..65535");
  const int p = port == 0 ? http_.bind_to_any_port(host) : (http_.bind_to_port(host, port) ? port : -1);
  if (p < 0)
    throw Error(who_ + ": cannot listen on " + host + ":" + std::to_string(port) +
                " (address in use or not an address of this machine)");
  port_ = p;
  return p;
}

void HttpListener::run() {
  if (port_ < 0) throw Error(who_ + ": bind() before run()");
  http_.listen_after_bind();
}

int HttpListener::start() {
  if (port_ < 0) throw Error(who_ + ": bind() before start()");
  thread_ = std::thread([this] { http_.listen_after_bind(); });
  for (int i = 0; i < 5000 && !http_.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  if (!http_.is_running()) throw Error(who_ + ": the server did not start");
  return port_;
}

void HttpListener::stop() {
  http_.stop();
  if (thread_.joinable()) thread_.join();
}

}  // namespace codetalker::serve
