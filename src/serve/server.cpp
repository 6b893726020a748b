#include "codetalker/serve/server.h"

#include <httplib.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <map>
#include <thread>

#include "assets.h"
#include "codetalker/io/error.h"
#include "codetalker/serve/store.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace codetalker::serve {

namespace {

// httplib's ThreadPool queues without bound; this one holds at most
// `max_queued` connections: when full, enqueue() (called by the accept loop)
// waits, so further connections wait in the kernel's listen backlog.
class BoundedPool : public httplib::TaskQueue {
 public:
  BoundedPool(int threads, int max_queued) : max_queued_(static_cast<size_t>(max_queued)) {
    for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { work(); });
  }
  void enqueue(std::function<void()> fn) override {
    std::unique_lock<std::mutex> lock(mutex_);
    space_.wait(lock, [&] { return jobs_.size() < max_queued_ || shutdown_; });
    jobs_.push_back(std::move(fn));
    ready_.notify_one();
  }
  void shutdown() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      shutdown_ = true;
    }
    ready_.notify_all();
    space_.notify_all();
    for (auto& t : workers_) t.join();
  }

 private:
  void work() {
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
  size_t max_queued_;
  std::vector<std::thread> workers_;
  std::deque<std::function<void()>> jobs_;
  std::mutex mutex_;
  std::condition_variable ready_, space_;
  bool shutdown_ = false;
};

struct Media {
  std::string path;  // absolute file
  std::string mime;
};

const char* mime_of(const std::string& name) {
  const std::string ext = fs::path(name).extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".webm") return "video/webm";
  if (ext == ".mp4" || ext == ".m4v") return "video/mp4";
  return "application/octet-stream";
}

void send_json(httplib::Response& res, int status, const json& body) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  res.set_content(body.dump(), "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, status, json{{"error", message}});
}

int http_status(Status s) {
  switch (s) {
    case Status::Ok: return 200;
    case Status::UnknownParticipant:
    case Status::UnknownPair: return 404;
    case Status::BadQuestion: return 400;
    case Status::PlayLimit: return 429;
    case Status::AlreadyAnswered:
    case Status::AlreadyFinished: return 409;
    case Status::NotPlayed:
    case Status::Incomplete: return 412;
    case Status::Full: return 503;
  }
  return 500;
}

// A request body: a JSON object with exactly the fields `spec` names
// (field -> 's' short string, 'i' integer). Empty optional = error sent.
std::optional<json> parse_body(const httplib::Request& req, httplib::Response& res,
                               const std::vector<std::pair<const char*, char>>& spec, size_t max_body) {
  const std::string type = req.get_header_value("Content-Type");
  if (type.compare(0, 16, "application/json") != 0) {
    send_error(res, 415, "the body must be application/json");
    return std::nullopt;
  }
  if (req.body.size() > max_body) {
    send_error(res, 413, "the body is larger than " + std::to_string(max_body) + " bytes");
    return std::nullopt;
  }
  json j = json::parse(req.body, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    send_error(res, 400, "the body must be a JSON object");
    return std::nullopt;
  }
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool known = false;
    for (const auto& [name, kind] : spec) known |= it.key() == name;
    if (!known) {
      send_error(res, 400, "unknown field '" + it.key().substr(0, 64) + "'");
      return std::nullopt;
    }
  }
  for (const auto& [name, kind] : spec) {
    auto it = j.find(name);
    const bool ok = it != j.end() && (kind == 's' ? it->is_string() && it->get_ref<const std::string&>().size() <= 256
                                                  : it->is_number_integer());
    if (!ok) {
      send_error(res, 400, std::string("field '") + name + "' is missing or not " +
                               (kind == 's' ? "a string (at most 256 bytes)" : "an integer"));
      return std::nullopt;
    }
  }
  return j;
}

}  // namespace

struct StudyServer::Impl {
  Study study;
  ServerOptions options;
  StudyStore store;
  httplib::Server http;
  std::map<std::string, Media> media;         // URL path -> file
  std::map<std::string, std::string> urls;    // study video path -> URL path
  std::map<std::string, const StudyPair*> pairs;
  std::thread thread;
  int port = -1;

  Impl(const Study& s, const std::string& db, ServerOptions o)
      : study(s), options(std::move(o)), store(s, db, store_options(options)) {}

  static StudyStore::Options store_options(const ServerOptions& o) {
    StudyStore::Options so;
    so.max_participants = o.max_participants;
    return so;
  }

  json state_json(const ParticipantState& p) {
    json j;
    j["token"] = p.token;
    j["questions"] = study.questions;
    j["max_plays"] = study.max_plays;
    j["finished"] = p.finished_at.has_value();
    if (p.finished_at) j["code"] = p.code;
    j["pairs"] = json::array();
    for (const auto& a : p.order) {
      const StudyPair& sp = *pairs.at(a.pair);
      const StudyVideo& left = a.swapped ? sp.b : sp.a;
      const StudyVideo& right = a.swapped ? sp.a : sp.b;
      const auto& plays = p.plays.at(a.pair);
      json answers = json::array();
      for (int v : p.answers.at(a.pair)) answers.push_back(v < 0 ? json(nullptr) : json(v == 0 ? "left" : "right"));
      j["pairs"].push_back({{"id", a.pair},
                            {"left", urls.at(left.video)},
                            {"right", urls.at(right.video)},
                            {"plays", {{"left", plays[0]}, {"right", plays[1]}}},
                            {"answers", answers}});
    }
    return j;
  }

  void routes() {
    for (const auto& p : study.pairs) {
      pairs[p.id] = &p;
      for (const StudyVideo* v : {&p.a, &p.b}) {
        const std::string url = "/media/" + fnv1a_hex(study.fingerprint() + '\n' + v->video) +
                                fs::path(v->video).extension().string();
        urls[v->video] = url;
        media[url] = {study.video_path(*v), mime_of(v->video)};
      }
    }
    for (const EmbeddedFile& f : embedded_files()) {
      const std::string name = f.name, url = name == "index.html" ? "/" : "/" + name;
      const std::string body(f.data, f.size), mime = mime_of(name);
      http.Get(url, [body, mime](const httplib::Request&, httplib::Response& res) {
        res.set_header("Cache-Control", "no-cache");
        res.set_content(body, mime.c_str());
      });
    }
    http.Get("/healthz", [](const httplib::Request&, httplib::Response& res) { send_json(res, 200, {{"ok", true}}); });
    http.Get("/api/study", [this](const httplib::Request&, httplib::Response& res) {
      send_json(res, 200,
                {{"title", study.title},
                 {"instructions", study.instructions},
                 {"questions", study.questions},
                 {"max_plays", study.max_plays},
                 {"pairs", study.pairs.size()}});
    });
    http.Post("/api/participants", [this](const httplib::Request& req, httplib::Response& res) {
      if (!req.body.empty() && !parse_body(req, res, {}, options.max_body)) return;
      Result why;
      auto p = store.create_participant(req.get_header_value("User-Agent"), &why);
      if (!p) return send_error(res, http_status(why.status), why.message);
      send_json(res, 201, state_json(*p));
    });
    http.Get(R"(/api/participants/([0-9a-f]{32}))", [this](const httplib::Request& req, httplib::Response& res) {
      auto p = store.participant(req.matches[1]);
      if (!p) return send_error(res, 404, "unknown participant token");
      send_json(res, 200, state_json(*p));
    });
    http.Post("/api/plays", [this](const httplib::Request& req, httplib::Response& res) {
      auto j = parse_body(req, res, {{"token", 's'}, {"pair", 's'}, {"side", 's'}}, options.max_body);
      if (!j) return;
      auto side = parse_side((*j)["side"]);
      if (!side) return send_error(res, 400, "side must be \"left\" or \"right\"");
      Result r = store.record_play((*j)["token"], (*j)["pair"], *side);
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"ok", true}, {"plays_left", r.plays_left}});
    });
    http.Post("/api/answers", [this](const httplib::Request& req, httplib::Response& res) {
      auto j = parse_body(req, res, {{"token", 's'}, {"pair", 's'}, {"question", 'i'}, {"choice", 's'}},
                          options.max_body);
      if (!j) return;
      auto choice = parse_side((*j)["choice"]);
      if (!choice) return send_error(res, 400, "choice must be \"left\" or \"right\"");
      const int64_t q = (*j)["question"];
      if (q < 0 || q >= static_cast<int64_t>(study.questions.size()))
        return send_error(res, 400, "question must be 0.." + std::to_string(study.questions.size() - 1));
      Result r = store.record_answer((*j)["token"], (*j)["pair"], static_cast<int>(q), *choice);
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"ok", true}});
    });
    http.Post("/api/finish", [this](const httplib::Request& req, httplib::Response& res) {
      auto j = parse_body(req, res, {{"token", 's'}}, options.max_body);
      if (!j) return;
      Result r = store.finish((*j)["token"]);
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"code", r.code}});
    });
    http.Get(R"(/media/([0-9a-f]{16}\.[a-z0-9]{1,5}))", [this](const httplib::Request& req, httplib::Response& res) {
      auto it = media.find(req.path);
      if (it == media.end()) return send_error(res, 404, "not found");
      std::error_code ec;
      const auto size = fs::file_size(it->second.path, ec);
      if (ec) return send_error(res, 404, "not found");
      const std::string path = it->second.path;
      res.set_header("Cache-Control", "private, max-age=3600");
      res.set_content_provider(static_cast<size_t>(size), it->second.mime.c_str(),
                               [path](size_t offset, size_t length, httplib::DataSink& sink) {
                                 std::FILE* f = std::fopen(path.c_str(), "rb");
                                 if (!f) return false;
                                 std::vector<char> buf(std::min<size_t>(length, 256 * 1024));
                                 bool ok = std::fseek(f, static_cast<long>(offset), SEEK_SET) == 0;
                                 const size_t got = ok ? std::fread(buf.data(), 1, buf.size(), f) : 0;
                                 std::fclose(f);
                                 return got > 0 && sink.write(buf.data(), got);
                               });
    });
    http.set_pre_routing_handler([](const httplib::Request& req, httplib::Response& res) {
      res.set_header("X-Content-Type-Options", "nosniff");
      res.set_header("Referrer-Policy", "no-referrer");
      res.set_header("X-Frame-Options", "DENY");
      res.set_header("Content-Security-Policy",
                     "default-src 'self'; media-src 'self'; object-src 'none'; frame-ancestors 'none'");
      if (req.method != "GET" && req.method != "HEAD" && req.method != "POST") {
        send_error(res, 405, "method not allowed");
        return httplib::Server::HandlerResponse::Handled;
      }
      return httplib::Server::HandlerResponse::Unhandled;
    });
    http.set_error_handler([](const httplib::Request&, httplib::Response& res) {
      if (res.body.empty()) {
        const char* what = res.status == 404 ? "not found" : res.status == 413 ? "request body too large" : "error";
        res.set_content(json{{"error", what}}.dump(), "application/json");
      }
    });
    http.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
      std::string what = "internal error";
      try {
        if (ep) std::rethrow_exception(ep);
      } catch (const std::exception& e) {
        what = e.what();
      } catch (...) {
      }
      std::fprintf(stderr, "study serve: %s\n", what.c_str());
      send_error(res, 500, "storage failure: nothing was recorded");
    });
    if (options.log) {
      auto log = options.log;
      http.set_logger([log](const httplib::Request& req, const httplib::Response& res) {
        std::string path = req.path;
        if (path.rfind("/api/participants/", 0) == 0) path = "/api/participants/<token>";  // no tokens in logs
        log(req.method + " " + path + " " + std::to_string(res.status));
      });
    }
    const int threads = std::max(1, options.threads), queued = std::max(1, options.max_queued);
    http.new_task_queue = [threads, queued] { return new BoundedPool(threads, queued); };
    // httplib's default also sets SO_REUSEPORT, which would let a second server (with another
    // database) share the port and silently take half the participants: SO_REUSEADDR only.
    http.set_socket_options([](socket_t sock) {
      int yes = 1;
      ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    });
    http.set_payload_max_length(options.max_body);
    http.set_read_timeout(options.read_timeout_s, 0);
    http.set_write_timeout(options.write_timeout_s, 0);
    http.set_keep_alive_timeout(options.keep_alive_s);
    http.set_keep_alive_max_count(100);
  }
};

StudyServer::StudyServer(const Study& study, const std::string& db_path, ServerOptions options)
    : impl_(std::make_unique<Impl>(study, db_path, std::move(options))) {
  impl_->routes();
}

StudyServer::~StudyServer() { stop(); }

int StudyServer::bind() {
  if (impl_->port >= 0) return impl_->port;
  const auto& o = impl_->options;
  if (o.port < 0 || o.port > 65535) throw Error("study serve: --port must be 0..65535");
  const int port = o.port == 0 ? impl_->http.bind_to_any_port(o.host)
                               : (impl_->http.bind_to_port(o.host, o.port) ? o.port : -1);
  if (port < 0)
    throw Error("study serve: cannot listen on " + o.host + ":" + std::to_string(o.port) +
                " (address in use or not an address of this machine)");
  impl_->port = port;
  return port;
}

void StudyServer::run() {
  bind();
  impl_->http.listen_after_bind();
}

int StudyServer::start() {
  const int p = bind();
  impl_->thread = std::thread([this] { impl_->http.listen_after_bind(); });
  for (int i = 0; i < 5000 && !impl_->http.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  if (!impl_->http.is_running()) throw Error("study serve: the server did not start");
  return p;
}

void StudyServer::stop() {
  if (!impl_) return;
  impl_->http.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

int StudyServer::port() const { return impl_->port; }

std::string StudyServer::media_url(const StudyVideo& v) const { return impl_->urls.at(v.video); }

}  // namespace codetalker::serve
