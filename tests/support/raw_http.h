// A raw HTTP/1.1 exchange over loopback, for server tests that must send exactly
// what a client library would refuse to (malformed requests, paths as given), and the
// pieces of hostile-client tests: connections held open, a second client address.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

namespace codetalker::test {

struct Reply {
  int status = 0;  // 0 = no HTTP answer (connection refused, closed, timed out)
  std::string head, body;
  nlohmann::json js() const { return nlohmann::json::parse(body, nullptr, false); }
};

// Sends `request` as given, reads to EOF or until nothing came for `timeout_ms`.
// `from`: the loopback address to connect from ("127.0.0.2": another client address to the
// server's per-address connection cap); null = the system's choice (127.0.0.1).
Reply raw_request(int port, const std::string& request, int timeout_ms = 10000, const char* from = nullptr);
Reply raw_get(int port, const std::string& path, const char* from = nullptr);

// A connected socket to 127.0.0.1:port (from `from`, as above), or -1; the caller closes it.
int raw_connect(int port, const char* from = nullptr);
// Sends all of `bytes` (false when the connection is gone).
bool raw_send(int fd, const std::string& bytes);
// True when the peer has closed `fd` (EOF or reset) within `timeout_ms`; data read is dropped.
bool raw_closed_within(int fd, int timeout_ms);

}  // namespace codetalker::test
