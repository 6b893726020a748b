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
#include "http_util.h"
#include "codetalker/io/error.h"
#include "codetalker/serve/store.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace codetalker::serve {

namespace {

struct Media {
  std::string path;  // absolute file
  std::string mime;
};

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
  HttpListener listener{http, "study serve"};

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
    serve_embedded(http, embedded_files());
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
    HttpLimits limits;
    limits.threads = options.threads;
    limits.max_queued = options.max_queued;
    limits.max_body = options.max_body;
    limits.read_timeout_s = options.read_timeout_s;
    limits.write_timeout_s = options.write_timeout_s;
    limits.keep_alive_s = options.keep_alive_s;
    configure_server(http, limits);
  }
};

StudyServer::StudyServer(const Study& study, const std::string& db_path, ServerOptions options)
    : impl_(std::make_unique<Impl>(study, db_path, std::move(options))) {
  impl_->routes();
}

StudyServer::~StudyServer() { stop(); }

int StudyServer::bind() { return impl_->listener.bind(impl_->options.host, impl_->options.port); }

void StudyServer::run() {
  bind();
  impl_->listener.run();
}

int StudyServer::start() {
  bind();
  return impl_->listener.start();
}

void StudyServer::stop() {
  if (impl_) impl_->listener.stop();
}

int StudyServer::port() const { return impl_->listener.port(); }

std::string StudyServer::media_url(const StudyVideo& v) const { return impl_->urls.at(v.video); }

}  // namespace codetalker::serve
