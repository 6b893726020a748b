// A raw HTTP/1.1 exchange over loopback, for server tests that must send exactly
// what a client library would refuse to (malformed requests, paths as given).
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
Reply raw_request(int port, const std::string& request, int timeout_ms = 10000);
Reply raw_get(int port, const std::string& path);

}  // namespace codetalker::test
