#include "codetalker/serve/server.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>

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

// A request body: a JSON object with exactly the fields `spec` names (field -> 's' short
// string, 'i' integer), each once. HttpError otherwise.
json parse_body(const Request& req, const std::vector<std::pair<const char*, char>>& spec) {
  if (req.media_type() != "application/json") throw HttpError{415, "the body must be application/json"};
  json j = parse_json_object(req.body);
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool known = false;
    for (const auto& [name, kind] : spec) known |= it.key() == name;
    if (!known) throw HttpError{400, "unknown field '" + utf8_prefix(it.key(), 64) + "'"};
  }
  for (const auto& [name, kind] : spec) {
    auto it = j.find(name);
    const bool ok = it != j.end() && (kind == 's' ? it->is_string() && it->get_ref<const std::string&>().size() <= 256
                                                  : it->is_number_integer());
    if (!ok)
      throw HttpError{400, std::string("field '") + name + "' is missing or not " +
                               (kind == 's' ? "a string (at most 256 bytes)" : "an integer")};
  }
  return j;
}

// The one byte range a Range header asks of a file of `size` bytes ("bytes=a-b", "a-", "-n").
// None: send the whole file (no Range, another unit, or several ranges: RFC 9110 lets a server
// ignore Range, and one answer per request bounds what a request can make the server send).
// HttpError 416 for a range that starts past the end.
std::optional<std::pair<uint64_t, uint64_t>> byte_range(const std::string& header, uint64_t size) {
  if (header.rfind("bytes=", 0) != 0 || header.find(',') != std::string::npos) return std::nullopt;
  const std::string spec = header.substr(6);
  const size_t dash = spec.find('-');
  if (dash == std::string::npos) return std::nullopt;
  auto number = [](const std::string& t, uint64_t* v) {
    if (t.empty() || t.size() > 18 || t.find_first_not_of("0123456789") != std::string::npos) return false;
    *v = std::stoull(t);
    return true;
  };
  uint64_t first = 0, last = 0;
  const std::string a = spec.substr(0, dash), b = spec.substr(dash + 1);
  if (a.empty()) {  // the last b bytes
    if (!number(b, &last) || last == 0) return std::nullopt;
    if (size == 0) throw HttpError{416, "the range is outside the file"};
    return std::make_pair(size - std::min(last, size), size - 1);
  }
  if (!number(a, &first)) return std::nullopt;
  if (!b.empty() && (!number(b, &last) || last < first)) return std::nullopt;
  if (first >= size) throw HttpError{416, "the range starts past the end of the file"};
  return std::make_pair(first, b.empty() ? size - 1 : std::min(last, size - 1));
}

std::string read_span(const std::string& path, uint64_t first, uint64_t count) {
  std::ifstream in(path, std::ios::binary);
  std::string out(static_cast<size_t>(count), '\0');
  if (!in.seekg(static_cast<std::streamoff>(first)) || !in.read(out.data(), static_cast<std::streamsize>(count)))
    throw HttpError{404, "not found"};
  return out;
}

// Store calls: a failure there means the request was not recorded.
template <typename F>
auto stored(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "study serve: %s\n", escape_text(e.what()).c_str());
    throw HttpError{500, "storage failure: nothing was recorded"};
  }
}

}  // namespace

struct StudyServer::Impl {
  Study study;
  ServerOptions options;
  StudyStore store;
  HttpServer http{"study serve"};
  std::map<std::string, Media> media;         // URL path -> file
  std::map<std::string, std::string> urls;    // study video path -> URL path
  std::map<std::string, const StudyPair*> pairs;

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
    http.get("/healthz", [](const Request&, Response& res) { send_json(res, 200, {{"ok", true}}); }, /*quick=*/true);
    http.get("/api/study", [this](const Request&, Response& res) {
      send_json(res, 200,
                {{"title", study.title},
                 {"instructions", study.instructions},
                 {"questions", study.questions},
                 {"max_plays", study.max_plays},
                 {"pairs", study.pairs.size()}});
    }, /*quick=*/true);
    // JSON only (an empty body or {}): a page of another site cannot send that without a preflight.
    http.post("/api/participants", [this](const Request& req, Response& res) {
      if (req.media_type() != "application/json") throw HttpError{415, "the body must be application/json ({} or empty)"};
      if (!req.body.empty()) parse_body(req, {});
      Result why;
      auto p = stored([&] { return store.create_participant(escape_text(utf8_prefix(req.header("User-Agent"), 256)), &why); });
      if (!p) return send_error(res, http_status(why.status), why.message);
      send_json(res, 201, state_json(*p));
    });
    http.get(R"(/api/participants/([0-9a-f]{32}))", [this](const Request& req, Response& res) {
      auto p = stored([&] { return store.participant(req.matches[0]); });
      if (!p) return send_error(res, 404, "unknown participant token");
      send_json(res, 200, state_json(*p));
    });
    http.post("/api/plays", [this](const Request& req, Response& res) {
      const json j = parse_body(req, {{"token", 's'}, {"pair", 's'}, {"side", 's'}});
      auto side = parse_side(j["side"]);
      if (!side) return send_error(res, 400, "side must be \"left\" or \"right\"");
      Result r = stored([&] { return store.record_play(j["token"], j["pair"], *side); });
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"ok", true}, {"plays_left", r.plays_left}});
    });
    http.post("/api/answers", [this](const Request& req, Response& res) {
      const json j = parse_body(req, {{"token", 's'}, {"pair", 's'}, {"question", 'i'}, {"choice", 's'}});
      auto choice = parse_side(j["choice"]);
      if (!choice) return send_error(res, 400, "choice must be \"left\" or \"right\"");
      const int64_t q = j["question"];
      if (q < 0 || q >= static_cast<int64_t>(study.questions.size()))
        return send_error(res, 400, "question must be 0.." + std::to_string(study.questions.size() - 1));
      Result r = stored([&] { return store.record_answer(j["token"], j["pair"], static_cast<int>(q), *choice); });
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"ok", true}});
    });
    http.post("/api/finish", [this](const Request& req, Response& res) {
      const json j = parse_body(req, {{"token", 's'}});
      Result r = stored([&] { return store.finish(j["token"]); });
      if (!r.ok()) return send_error(res, http_status(r.status), r.message);
      send_json(res, 200, {{"code", r.code}});
    });
    http.get(R"(/media/([0-9a-f]{16}\.[a-z0-9]{1,5}))", [this](const Request& req, Response& res) {
      auto it = media.find(req.path);
      if (it == media.end()) return send_error(res, 404, "not found");
      std::error_code ec;
      const uint64_t size = fs::file_size(it->second.path, ec);
      if (ec) return send_error(res, 404, "not found");
      res.set_header("Accept-Ranges", "bytes");
      res.set_header("Cache-Control", "private, max-age=3600");
      std::optional<std::pair<uint64_t, uint64_t>> range;
      try {
        range = byte_range(req.header("Range"), size);
      } catch (const HttpError& e) {
        res.set_header("Content-Range", "bytes */" + std::to_string(size));
        return send_error(res, e.status, e.message);
      }
      if (!range) return res.set_content(read_span(it->second.path, 0, size), it->second.mime);
      res.status = 206;
      res.set_header("Content-Range", "bytes " + std::to_string(range->first) + "-" + std::to_string(range->second) +
                                          "/" + std::to_string(size));
      res.set_content(read_span(it->second.path, range->first, range->second - range->first + 1), it->second.mime);
    });
    if (options.log) {
      auto log = options.log;
      http.set_logger([log](const Request& req, const Response& res, double ms) {
        std::string path = req.path.empty() ? req.target : req.path;
        if (path.rfind("/api/participants/", 0) == 0) path = "/api/participants/<token>";  // no tokens in logs
        char took[32];
        std::snprintf(took, sizeof took, " %.1f ms", ms);
        log(escape_text(req.method.empty() ? "-" : req.method) + " " + escape_text(path.empty() ? "-" : path) + " " +
            std::to_string(res.status) + took);
      });
    }
    HttpLimits limits;
    limits.threads = options.threads;
    limits.max_queued = options.max_queued;
    limits.max_body = options.max_body;
    limits.head_timeout_s = options.head_timeout_s;
    limits.body_timeout_s = options.body_timeout_s;
    limits.write_timeout_s = options.write_timeout_s;
    limits.keep_alive_s = options.keep_alive_s;
    limits.max_connections = options.max_connections;
    limits.max_per_address = options.max_per_address;
    limits.allowed_hosts = options.allowed_hosts;
    http.set_limits(limits);
  }
};

StudyServer::StudyServer(const Study& study, const std::string& db_path, ServerOptions options)
    : impl_(std::make_unique<Impl>(study, db_path, std::move(options))) {
  impl_->routes();
}

StudyServer::~StudyServer() { stop(); }

int StudyServer::bind() { return impl_->http.bind(impl_->options.host, impl_->options.port); }

void StudyServer::run() {
  bind();
  impl_->http.run();
}

int StudyServer::start() {
  bind();
  return impl_->http.start();
}

void StudyServer::stop() {
  if (impl_) impl_->http.stop();
}

int StudyServer::port() const { return impl_->http.port(); }

std::string StudyServer::media_url(const StudyVideo& v) const { return impl_->urls.at(v.video); }

}  // namespace codetalker::serve
