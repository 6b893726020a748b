// What both web servers (`study serve`, `serve`) share: requests and responses as plain
// values, the text rules for untrusted input (UTF-8, log escaping, truncation), query,
// multipart and JSON-object parsing that refuses ambiguity, and HttpServer (http_server.cpp):
// Boost.Beast underneath, with deadlines, size caps and connection caps (docs/SERVING.md
// says why not cpp-httplib). Private to src/serve: no HTTP library is part of the public API.
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace codetalker::serve {

// ---------------------------------------------------------------- text of untrusted input

bool valid_utf8(std::string_view s);
// At most `max_bytes` of `s`, cut on a code-point boundary (s must be valid UTF-8).
std::string utf8_prefix(std::string_view s, size_t max_bytes);
// For logs and echoes: printable ASCII and valid UTF-8 kept; control characters, DEL,
// invalid bytes and backslashes written as \xNN, so a log line can never be forged or broken.
std::string escape_text(std::string_view s);
std::string lower_ascii(std::string_view s);

// An error a request earns: its HTTP status and message (thrown by handlers and the parsers below).
struct HttpError {
  int status;
  std::string message;
};

// ---------------------------------------------------------------- requests and responses

using Fields = std::vector<std::pair<std::string, std::string>>;

struct Request {
  std::string method, target;  // as sent
  std::string path;            // percent-decoded, valid UTF-8
  Fields params;               // the query, decoded; each key once, keys and values valid UTF-8
  Fields headers;              // as sent (names in their case)
  std::string body;
  std::string remote_addr;
  std::vector<std::string> matches;  // the route pattern's groups

  bool has_param(std::string_view key) const;
  std::string param(std::string_view key) const;    // "" when absent
  std::string header(std::string_view name) const;  // case-insensitive; "" when absent
  // Content-Type's "type/subtype", lower-cased, without parameters ("" when absent).
  std::string media_type() const;
};

struct Response {
  int status = 200;
  Fields headers;
  std::string body;
  void set_header(std::string name, std::string value);
  void set_content(std::string content, const std::string& type);
};

void send_json(Response& res, int status, const nlohmann::json& body);
void send_error(Response& res, int status, const std::string& message);

// Query text "a=1&b=%C3%A9" → fields. HttpError 400 naming the key for bad escapes, invalid
// UTF-8 and repeated keys.
Fields parse_query(std::string_view query);
// Percent-decoding of a path; std::nullopt-like failure reported as HttpError 400.
std::string decode_path(std::string_view path);

// One part of a multipart/form-data body.
struct FormPart {
  std::string name, filename, content_type, content;
};
// HttpError 400 for a missing boundary, broken framing, a part without a name, names or
// filenames that are not UTF-8, and a name sent twice.
std::vector<FormPart> parse_multipart(const Request& req);

// A JSON object whose keys are each given once (HttpError 400 otherwise, naming the problem).
nlohmann::json parse_json_object(const std::string& body);

const char* mime_of(const std::string& name);

// ---------------------------------------------------------------- the server

struct HttpLimits {
  int threads = 8;         // request workers (handlers run there, never reading sockets)
  int max_queued = 64;     // complete requests waiting for a worker; beyond: 503 at once
  size_t max_body = 16 * 1024;  // bytes of any body, chunked or not (413 and close beyond)
  double head_timeout_s = 10;   // the whole request head (line + headers) must arrive within this
  double body_timeout_s = 60;   // ... and the whole body within this after the head
  double write_timeout_s = 30;  // the whole response must be taken within this
  double keep_alive_s = 5;      // an idle keep-alive connection is closed after this
  size_t max_header_bytes = 64 * 1024;  // request line + headers (431 and close beyond)
  int max_header_count = 100;           // header lines (431 and close beyond)
  int max_connections = 256;            // open connections in all (503 and close beyond)
  int max_per_address = 32;             // open connections from one client address
  // Host names accepted besides IP literals and "localhost" (DNS rebinding: a name that
  // resolves to this server is refused unless listed here).
  std::vector<std::string> allowed_hosts;
  std::string content_security_policy =
      "default-src 'self'; media-src 'self'; object-src 'none'; frame-ancestors 'none'";
};

using Handler = std::function<void(const Request&, Response&)>;

struct Route {
  std::string method;   // GET routes answer HEAD too
  std::string pattern;  // a std::regex matched against the whole decoded path (or the path itself: exact)
  Handler handler;
  size_t max_body = 0;  // 0 = HttpLimits::max_body
  bool quick = false;   // answered on the I/O thread (static files, /healthz): never queued behind work
  bool exact = false;   // `pattern` is a plain path
};

// Owns the listening socket, one I/O thread and the worker pool. `who` prefixes error messages.
class HttpServer {
 public:
  explicit HttpServer(std::string who);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  void set_limits(const HttpLimits& limits);  // before bind()
  void add(Route route);
  void get(const std::string& pattern, Handler h, bool quick = false) { add({"GET", pattern, std::move(h), 0, quick}); }
  void post(const std::string& pattern, Handler h, size_t max_body = 0) { add({"POST", pattern, std::move(h), max_body}); }
  void del(const std::string& pattern, Handler h) { add({"DELETE", pattern, std::move(h)}); }
  // Called after every answered request, on whichever thread answered it; must not throw
  // (a throw is caught and ignored). `ms`: from the end of the head to the answer.
  void set_logger(std::function<void(const Request&, const Response&, double ms)> log);

  int bind(const std::string& host, int port);  // port 0 = any free port; Error when taken
  void run();                                   // serves until stop()
  int start();                                  // run() on a background thread; returns the port
  void stop();                                  // no new connections; requests in flight finish
  int port() const;

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

struct EmbeddedFile;
// GET routes for embedded files: index.html at "/", every other file at "/<name>";
// `edit` (optional) may rewrite a file's text once, at registration.
void serve_embedded(HttpServer& http, const std::vector<EmbeddedFile>& files,
                    const std::function<std::string(const std::string& name, std::string body)>& edit = {});

}  // namespace codetalker::serve
