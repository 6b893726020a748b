// `codetalker study serve`: the user study's web server (src/serve/http_util.h). A thin
// HTTP layer over StudyStore (which holds the rules): the page (embedded in
// the binary), the JSON API and the study's videos, nothing else.
//
//   GET  /healthz                     {"ok": true}
//   GET  /api/study                   title, instructions, questions, max_plays, number of pairs
//   POST /api/participants            {} -> {"token", "pairs": [{"id", "left", "right", ...}], ...}
//   GET  /api/participants/<token>    the same state, to resume after a reload (404 unknown)
//   POST /api/plays   {"token", "pair", "side": "left"|"right"}          200 | 429 past max_plays
//   POST /api/answers {"token", "pair", "question": i, "choice": "left"|"right"}
//                                     200 | 409 answered already | 412 before both videos were played
//   POST /api/finish  {"token"}       {"code"} | 412 while questions are unanswered
//   GET  /media/<id>.mp4              a video listed in study.yaml (opaque names: they do not tell
//                                     the methods apart); any other path is 404
// Errors are {"error": "..."}: 400 invalid JSON, fields or text (not UTF-8, a key twice), 403 a
// cross-origin change or a Host name not allowed, 404 unknown token or pair, 413 body over the
// limit, 415 not application/json, 416 a range past the end, 431 headers too large, 500 storage
// failure (the answer was not stored), 503 too many connections.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/serve/study.h"

namespace codetalker::serve {

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                  // 0 = any free port (see StudyServer::port)
  int threads = 8;                  // request workers
  int max_queued = 64;              // complete requests waiting for a worker; beyond, 503 at once
  size_t max_body = 16 * 1024;      // bytes of a JSON request body (413 beyond)
  int64_t max_participants = 100000;
  // Deadlines: the whole request head, then the whole body, must arrive within these (a slow
  // client is dropped, never holding a worker); the answer must be taken within write_timeout_s.
  double head_timeout_s = 10, body_timeout_s = 30, write_timeout_s = 30, keep_alive_s = 5;
  int max_connections = 256;  // open connections (503 and close beyond); also the listen backlog
  int max_per_address = 32;   // open connections from one client address
  std::vector<std::string> allowed_hosts;  // Host names accepted besides IP literals and localhost
  // One line per request ("POST /api/answers 200 1.2 ms"); null = none.
  std::function<void(const std::string&)> log;
};

class StudyServer {
 public:
  // Opens (or creates) the database; throws codetalker::Error on failure.
  StudyServer(const Study& study, const std::string& db_path, ServerOptions options = {});
  ~StudyServer();  // stops and joins
  StudyServer(const StudyServer&) = delete;
  StudyServer& operator=(const StudyServer&) = delete;

  // Binds (throws codetalker::Error when the address is taken) and returns the port.
  int bind();
  // Serves until stop(); binds first if needed.
  void run();
  // bind() + run() on a background thread; returns the port.
  int start();
  void stop();
  int port() const;
  // The URL path a study video is served at (e.g. "/media/3f2a....mp4").
  std::string media_url(const StudyVideo& video) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::serve
