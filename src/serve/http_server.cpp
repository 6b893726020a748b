// HttpServer: Boost.Beast on one I/O thread, handlers on a bounded worker pool.
//
// The I/O thread alone touches sockets: it accepts (connection caps), reads each request
// head and body under a total deadline and a byte limit (chunked bodies included), and
// writes answers under a deadline. Only a complete request reaches a worker, so a slow or
// silent client costs a socket and a timer, never a thread. See docs/SERVING.md.
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http/read.hpp>
#include <boost/beast/http/string_body.hpp>
#include <boost/beast/http/write.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <regex>
#include <thread>

#include "codetalker/io/error.h"
#include "http_util.h"

namespace codetalker::serve {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace {

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(std::max(0.001, s)));
}

// Workers behind a bounded queue: try_post refuses when it is full, so the I/O thread never waits.
class WorkerPool {
 public:
  WorkerPool(int threads, int max_queued) : max_queued_(static_cast<size_t>(std::max(1, max_queued))) {
    for (int i = 0; i < std::max(1, threads); ++i) workers_.emplace_back([this] { work(); });
  }
  ~WorkerPool() { shutdown(); }
  bool try_post(std::function<void()> job) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_ || jobs_.size() >= max_queued_) return false;
    jobs_.push_back(std::move(job));
    ready_.notify_one();
    return true;
  }
  void shutdown() {  // the queued jobs still run
    {
      std::lock_guard<std::mutex> lock(mutex_);
      shutdown_ = true;
    }
    ready_.notify_all();
    for (auto& t : workers_)
      if (t.joinable()) t.join();
  }

 private:
  void work() {
    for (;;) {
      std::function<void()> job;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        ready_.wait(lock, [&] { return !jobs_.empty() || shutdown_; });
        if (jobs_.empty()) return;
        job = std::move(jobs_.front());
        jobs_.pop_front();
      }
      try {
        job();
      } catch (...) {  // handlers are guarded (Impl::handle); this is only the hand-back failing
      }
    }
  }
  const size_t max_queued_;
  std::vector<std::thread> workers_;
  std::deque<std::function<void()>> jobs_;
  std::mutex mutex_;
  std::condition_variable ready_;
  bool shutdown_ = false;
};

// DNS rebinding: a page at attacker.example whose name resolves to this server sends
// "Host: attacker.example". IP literals and localhost cannot be rebound; other names must be listed.
bool host_allowed(const std::string& host_header, const std::vector<std::string>& allowed) {
  std::string h = lower_ascii(host_header);
  if (h.empty()) return true;  // HTTP/1.0 without Host: no browser sends that
  if (h[0] == '[') {
    const size_t end = h.find(']');
    if (end == std::string::npos) return false;
    boost::system::error_code ec;
    asio::ip::make_address_v6(h.substr(1, end - 1), ec);
    return !ec;
  }
  const size_t colon = h.rfind(':');
  if (colon != std::string::npos) h = h.substr(0, colon);
  if (h == "localhost") return true;
  boost::system::error_code ec;
  asio::ip::make_address_v4(h, ec);
  if (!ec) return true;
  return std::any_of(allowed.begin(), allowed.end(), [&](const std::string& a) { return lower_ascii(a) == h; });
}

// A state-changing request from a page of another origin (a "simple" cross-origin POST needs
// no preflight) is refused: its Origin must name the Host it was sent to.
bool origin_allowed(const Request& req) {
  const std::string site = lower_ascii(req.header("Sec-Fetch-Site"));
  if (site == "cross-site") return false;
  const std::string origin = lower_ascii(req.header("Origin"));
  if (origin.empty()) return true;  // not a browser, or a same-origin GET
  const std::string host = lower_ascii(req.header("Host"));
  return origin == "http://" + host || origin == "https://" + host;
}

void add_security_headers(Response& res, const std::string& csp) {
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Referrer-Policy", "no-referrer");
  res.set_header("X-Frame-Options", "DENY");
  res.set_header("Content-Security-Policy", csp);
}

struct CompiledRoute {
  Route route;
  std::regex pattern;
};

class Session;

}  // namespace

struct HttpServer::Impl {
  std::string who;
  HttpLimits limits;
  std::vector<CompiledRoute> routes;
  std::function<void(const Request&, const Response&, double)> log;
  size_t largest_body = 0;

  std::mutex connections_mutex;  // declared before the I/O context: sessions release into it when destroyed
  int connections = 0;
  std::map<std::string, int> per_address;
  std::atomic<int> in_flight{0};  // requests handed to a worker and not yet written
  std::atomic<bool> stopping{false};

  std::unique_ptr<WorkerPool> pool;
  asio::io_context io{1};
  tcp::acceptor acceptor{io};
  asio::steady_timer accept_retry{io};
  // Keeps the I/O loop running with no socket operation pending (the listening socket closed by
  // stop(), a worker still computing an answer the loop must write).
  asio::executor_work_guard<asio::io_context::executor_type> keep_running = asio::make_work_guard(io);
  std::thread thread;
  std::atomic<bool> serving{false};
  int port = -1;

  bool admit(const std::string& address) {
    std::lock_guard<std::mutex> lock(connections_mutex);
    if (connections >= limits.max_connections || per_address[address] >= limits.max_per_address) {
      if (per_address[address] == 0) per_address.erase(address);
      return false;
    }
    ++connections;
    ++per_address[address];
    return true;
  }
  void release(const std::string& address) {
    std::lock_guard<std::mutex> lock(connections_mutex);
    --connections;
    if (--per_address[address] <= 0) per_address.erase(address);
  }

  void accept();

  // The I/O loop. An exception escaping a completion handler (bad_alloc, say) ends only the
  // connection it belonged to: the loop is entered again, never left to end the process.
  void serve_io() {
    serving = true;
    for (;;) {
      try {
        io.run();
        break;
      } catch (const std::exception& e) {
        std::fprintf(stderr, "%s: a connection failed: %s\n", who.c_str(), escape_text(e.what()).c_str());
      } catch (...) {
        std::fprintf(stderr, "%s: a connection failed\n", who.c_str());
      }
    }
    serving = false;
  }

  // The route for a request, or an HttpError (404, or 405 when only the method is wrong).
  const CompiledRoute& route_of(Request& req) const {
    const std::string method = req.method == "HEAD" ? "GET" : req.method;
    bool known_method = false, path_matched = false;
    for (const CompiledRoute& r : routes) known_method |= r.route.method == method;
    if (!known_method) throw HttpError{405, "method not allowed"};
    for (const CompiledRoute& r : routes) {
      std::smatch m;
      const bool match = r.route.exact ? req.path == r.route.pattern : std::regex_match(req.path, m, r.pattern);
      if (!match) continue;
      path_matched = true;
      if (r.route.method != method) continue;
      req.matches.clear();
      for (size_t i = 1; i < m.size(); ++i) req.matches.push_back(m[i].str());
      return r;
    }
    throw HttpError{path_matched ? 405 : 404, path_matched ? "method not allowed" : "not found"};
  }

  // Runs a handler; nothing it throws leaves this function.
  Response handle(const CompiledRoute& r, const Request& req) const {
    Response res;
    try {
      r.route.handler(req, res);
    } catch (const HttpError& e) {
      res = Response{};
      send_error(res, e.status, e.message);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s: internal error: %s\n", who.c_str(), escape_text(e.what()).c_str());
      res = Response{};
      send_error(res, 500, "internal error");
    } catch (...) {
      std::fprintf(stderr, "%s: internal error (not a std::exception)\n", who.c_str());
      res = Response{};
      send_error(res, 500, "internal error");
    }
    add_security_headers(res, limits.content_security_policy);
    return res;
  }

  void log_request(const Request& req, const Response& res, Clock::time_point since) const {
    if (!log) return;
    try {
      log(req, res, std::chrono::duration<double, std::milli>(Clock::now() - since).count());
    } catch (...) {  // a log line is never worth a request, let alone the process
    }
  }
};

namespace {

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(HttpServer::Impl& server, tcp::socket socket, std::string address)
      : server_(server), stream_(std::move(socket)), address_(std::move(address)) {}
  ~Session() { server_.release(address_); }
  void start() { read_head(); }

 private:
  const HttpLimits& limits() const { return server_.limits; }

  void read_head() {
    parser_.emplace();
    parser_->header_limit(static_cast<uint32_t>(std::min<size_t>(limits().max_header_bytes, UINT32_MAX)));
    parser_->body_limit(server_.largest_body);  // the route's own limit is set once the head names it
    req_ = Request{};
    req_.remote_addr = address_;
    // The whole head within the deadline (an idle keep-alive connection waits at most keep_alive_s).
    stream_.expires_after(seconds(served_ == 0 ? limits().head_timeout_s
                                               : std::min(limits().head_timeout_s, limits().keep_alive_s)));
    http::async_read_header(stream_, buffer_, *parser_,
                            [self = shared_from_this()](beast::error_code ec, size_t) { self->on_head(ec); });
  }

  void on_head(beast::error_code ec) {
    if (server_.stopping) return;  // stop(): no new requests, not even on open connections
    if (ec == http::error::header_limit) return fail(431, "the request head is larger than " +
                                                              std::to_string(limits().max_header_bytes) + " bytes");
    if (ec == http::error::body_limit) return fail(413, "the request body is larger than the limit");
    if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == asio::error::eof ||
        ec == asio::error::connection_reset || ec == asio::error::operation_aborted)
      return;  // gone, silent or too slow: the connection is closed
    if (ec) return fail(400, "malformed request (" + ec.message() + ")");
    head_done_ = Clock::now();
    const auto& h = parser_->get();
    req_.method = std::string(h.method_string());
    req_.target = std::string(h.target());
    size_t count = 0;
    for (const auto& f : h) {
      if (++count > static_cast<size_t>(limits().max_header_count))
        return fail(431, "the request has more than " + std::to_string(limits().max_header_count) + " header lines");
      req_.headers.emplace_back(std::string(f.name_string()), std::string(f.value()));
    }
    keep_alive_ = h.keep_alive();
    if (h.count(http::field::host) > 1) return fail(400, "the request has more than one Host header");
    if (h.count(http::field::content_length) > 1) return fail(400, "the request has more than one Content-Length header");
    if (h.count(http::field::transfer_encoding) && !parser_->chunked())
      return fail(400, "the only Transfer-Encoding accepted is chunked");
    try {
      if (req_.target.empty() || req_.target[0] != '/') throw HttpError{400, "the request target must be a path"};
      const size_t q = req_.target.find('?');
      req_.path = decode_path(std::string_view(req_.target).substr(0, q));
      if (q != std::string::npos) req_.params = parse_query(std::string_view(req_.target).substr(q + 1));
      if (!host_allowed(req_.header("Host"), limits().allowed_hosts))
        throw HttpError{403, "the Host header names neither an address of this server nor an allowed host name"};
      route_ = &server_.route_of(req_);
      if (req_.method != "GET" && req_.method != "HEAD" && !origin_allowed(req_))
        throw HttpError{403, "cross-origin requests that change state are refused"};
    } catch (const HttpError& e) {
      return fail(e.status, e.message);
    }
    const size_t limit = route_->route.max_body ? route_->route.max_body : limits().max_body;
    if (parser_->content_length() && *parser_->content_length() > limit)
      return fail(413, "the request body is larger than " + std::to_string(limit) + " bytes");
    parser_->body_limit(limit);
    if (parser_->is_done()) return dispatch();
    if (beast::iequals(req_.header("Expect"), "100-continue")) {
      static const char kContinue[] = "HTTP/1.1 100 Continue\r\n\r\n";
      stream_.expires_after(seconds(limits().write_timeout_s));
      asio::async_write(stream_, asio::buffer(kContinue, sizeof kContinue - 1),
                        [self = shared_from_this()](beast::error_code e, size_t) {
                          if (!e) self->read_body();
                        });
      return;
    }
    read_body();
  }

  void read_body() {
    stream_.expires_after(seconds(limits().body_timeout_s));
    http::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec == http::error::body_limit) return self->fail(413, "the request body is larger than the limit");
      if (ec == beast::error::timeout || ec == asio::error::connection_reset) return;
      if (ec) return self->fail(400, "malformed request body (" + ec.message() + ")");
      self->dispatch();
    });
  }

  void dispatch() {
    req_.body = std::move(parser_->get().body());
    const CompiledRoute* route = route_;
    if (route->route.quick) return answer(server_.handle(*route, req_), false, false);
    ++server_.in_flight;
    auto self = shared_from_this();
    const bool queued = server_.pool->try_post([self, route] {
      Response res = self->server_.handle(*route, self->req_);
      asio::post(self->stream_.get_executor(),
                 [self, res = std::move(res)]() mutable { self->answer(std::move(res), false, true); });
    });
    if (!queued) {
      --server_.in_flight;
      Response res;
      send_error(res, 503, "every worker is busy and the queue is full; retry later");
      add_security_headers(res, limits().content_security_policy);
      answer(std::move(res), false, false);
    }
  }

  // An error found by the I/O layer: answered, then the connection is closed.
  void fail(int status, const std::string& message) {
    Response res;
    send_error(res, status, message);
    add_security_headers(res, limits().content_security_policy);
    if (head_done_ == Clock::time_point{}) head_done_ = Clock::now();
    answer(std::move(res), true, false);
  }

  void answer(Response res, bool close, bool counted) {
    server_.log_request(req_, res, head_done_);
    out_ = {};
    out_.version(11);
    out_.result(static_cast<unsigned>(res.status));
    for (auto& kv : res.headers)
      if (kv.second.find_first_of("\r\n") == std::string::npos) out_.set(kv.first, kv.second);
    out_.body() = std::move(res.body);
    if (res.status < 200 || res.status == 204 || res.status == 304) out_.body().clear();  // these have no body
    out_.keep_alive(keep_alive_ && !close && served_ + 1 < 100 && !server_.stopping);
    out_.prepare_payload();
    if (req_.method == "HEAD") out_.body().clear();  // Content-Length stays: the size a GET gets
    stream_.expires_after(seconds(limits().write_timeout_s));
    http::async_write(stream_, out_, [self = shared_from_this(), counted](beast::error_code ec, size_t) {
      if (counted) --self->server_.in_flight;
      if (ec) return;
      ++self->served_;
      if (self->out_.keep_alive()) return self->read_head();
      self->linger();
    });
  }

  // A closing answer is read by the client only if its unread request bytes do not turn the
  // close into a reset: stop sending, then drain what comes for a moment.
  void linger() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    if (ec) return;
    drain_.resize(16 * 1024);
    stream_.expires_after(std::chrono::seconds(2));
    drain();
  }
  void drain() {
    stream_.async_read_some(asio::buffer(drain_), [self = shared_from_this()](beast::error_code ec, size_t n) {
      self->drained_ += n;
      if (!ec && self->drained_ < (4u << 20)) self->drain();
    });
  }

  HttpServer::Impl& server_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  http::response<http::string_body> out_;
  const CompiledRoute* route_ = nullptr;
  Request req_;
  Clock::time_point head_done_{};
  bool keep_alive_ = false;
  int served_ = 0;
  std::vector<char> drain_;
  size_t drained_ = 0;
  const std::string address_;
};

// Beyond the connection caps: a short answer written without waiting, then the close.
void refuse(tcp::socket& socket) {
  static const char kBusy[] =
      "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nConnection: close\r\n"
      "Content-Length: 35\r\n\r\n{\"error\": \"too many connections\"}\n";
  beast::error_code ec;
  socket.non_blocking(true, ec);
  socket.write_some(asio::buffer(kBusy, sizeof kBusy - 1), ec);
  socket.shutdown(tcp::socket::shutdown_send, ec);
  socket.close(ec);
}

}  // namespace

void HttpServer::Impl::accept() {
  acceptor.async_accept([this](beast::error_code ec, tcp::socket socket) {
    if (!acceptor.is_open()) return;
    if (ec) {  // out of descriptors, most likely: try again shortly instead of spinning
      accept_retry.expires_after(std::chrono::milliseconds(50));
      accept_retry.async_wait([this](beast::error_code e) {
        if (!e) accept();
      });
      return;
    }
    beast::error_code e;
    const std::string address = socket.remote_endpoint(e).address().to_string();
    if (e) return accept();
    if (!admit(address)) refuse(socket);
    else std::make_shared<Session>(*this, std::move(socket), address)->start();
    accept();
  });
}

HttpServer::HttpServer(std::string who) : impl_(std::make_shared<Impl>()) { impl_->who = std::move(who); }

HttpServer::~HttpServer() { stop(); }

void HttpServer::set_limits(const HttpLimits& limits) {
  impl_->limits = limits;
  for (const auto& r : impl_->routes) impl_->largest_body = std::max(impl_->largest_body, r.route.max_body);
  impl_->largest_body = std::max(impl_->largest_body, limits.max_body);
}

void HttpServer::add(Route route) {
  impl_->largest_body = std::max({impl_->largest_body, route.max_body, impl_->limits.max_body});
  std::regex pattern = route.exact ? std::regex() : std::regex(route.pattern);
  impl_->routes.push_back({std::move(route), std::move(pattern)});
}

void HttpServer::set_logger(std::function<void(const Request&, const Response&, double)> log) {
  impl_->log = std::move(log);
}

int HttpServer::bind(const std::string& host, int port) {
  Impl& s = *impl_;
  if (s.port >= 0) return s.port;
  if (port < 0 || port > 65535) throw Error(s.who + ": --port must be 0..65535");
  const std::string where = s.who + ": cannot listen on " + host + ":" + std::to_string(port);
  boost::system::error_code ec;
  tcp::endpoint endpoint;
  const auto address = asio::ip::make_address(host, ec);
  if (!ec) endpoint = tcp::endpoint(address, static_cast<unsigned short>(port));
  else {
    tcp::resolver resolver(s.io);
    auto found = resolver.resolve(host, std::to_string(port), ec);
    if (ec || found.empty()) throw Error(where + " (not an address of this machine)");
    endpoint = *found.begin();
  }
  // SO_REUSEADDR only (SO_REUSEPORT would let a second server share the port and take half the
  // requests); a listen backlog as deep as the connection cap.
  s.acceptor.open(endpoint.protocol(), ec);
  if (!ec) s.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) s.acceptor.bind(endpoint, ec);
  if (!ec) s.acceptor.listen(std::max(16, s.limits.max_connections), ec);
  if (ec) {
    s.acceptor.close(ec);
    throw Error(where + " (address in use or not an address of this machine)");
  }
  s.port = s.acceptor.local_endpoint().port();
  return s.port;
}

void HttpServer::run() {
  Impl& s = *impl_;
  if (s.port < 0) throw Error(s.who + ": bind() before run()");
  if (!s.pool) s.pool = std::make_unique<WorkerPool>(s.limits.threads, s.limits.max_queued);
  s.accept();
  s.serve_io();
}

int HttpServer::start() {
  Impl& s = *impl_;
  if (s.port < 0) throw Error(s.who + ": bind() before start()");
  if (!s.pool) s.pool = std::make_unique<WorkerPool>(s.limits.threads, s.limits.max_queued);
  s.accept();
  s.thread = std::thread([&s] { s.serve_io(); });
  return s.port;
}

void HttpServer::stop() {
  Impl& s = *impl_;
  if (s.stopping.exchange(true)) return;
  // No new connections (the listening socket is closed on its own thread), then the requests
  // in flight are answered, then the I/O thread ends.
  struct Closed {
    std::mutex m;
    std::condition_variable cv;
    bool done = false;
  };
  auto closed = std::make_shared<Closed>();
  asio::post(s.io, [&s, closed] {
    beast::error_code ec;
    s.acceptor.close(ec);
    s.accept_retry.cancel();
    std::lock_guard<std::mutex> lock(closed->m);
    closed->done = true;
    closed->cv.notify_all();
  });
  {
    std::unique_lock<std::mutex> lock(closed->m);
    closed->cv.wait_for(lock, std::chrono::seconds(2), [&] { return closed->done || !s.serving; });
  }
  while (s.in_flight > 0 && s.serving) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  s.keep_running.reset();
  s.io.stop();
  if (s.thread.joinable()) s.thread.join();
  if (s.pool) s.pool->shutdown();
  beast::error_code ec;
  s.acceptor.close(ec);
}

int HttpServer::port() const { return impl_->port; }

}  // namespace codetalker::serve
