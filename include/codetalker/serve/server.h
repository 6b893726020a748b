// `codetalker study serve`: the user study's web server (cpp-httplib). A thin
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
// Errors are {"error": "..."}: 400 invalid JSON or fields, 404 unknown token or pair, 413 body over
// the limit, 415 not application/json, 500 storage failure (the answer was not stored).
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "codetalker/serve/study.h"

namespace codetalker::serve {

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                  // 0 = any free port (see StudyServer::port)
  int threads = 8;                  // request workers
  int max_queued = 64;              // accepted connections waiting for a worker; beyond, accept() pauses
  size_t max_body = 16 * 1024;      // bytes of a JSON request body (413 beyond)
  int64_t max_participants = 100000;
  int read_timeout_s = 10, write_timeout_s = 30, keep_alive_s = 5;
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
