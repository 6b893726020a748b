// Hostile clients against the HTTP layer both servers share (src/serve/http_server.cpp), through
// the study server (no LibTorch: fast): slow and idle connections, connection caps, header
// and chunked-body bombs, text that is not UTF-8, forged log lines, range amplification,
// cross-origin and rebinding requests, ambiguous framing. Each attack runs as a bounded loop
// over loopback; after it, an ordinary request must still get its correct answer (issue 32).
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <memory>
#include <set>
#include <mutex>
#include <thread>
#include <vector>

#include "codetalker/serve/process.h"
#include "codetalker/serve/secret.h"
#include "codetalker/serve/server.h"
#include "codetalker/serve/store.h"
#include "raw_http.h"
#include "study_fixture.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using nlohmann::json;
using test::raw_connect;
using test::raw_get;
using test::raw_request;
using test::raw_send;
using test::Reply;

// Sends `piece` until the server answers (or `max_bytes` went); returns the bytes sent.
size_t send_until_answered(int fd, const std::string& piece, size_t max_bytes) {
  size_t sent = 0;
  while (sent < max_bytes) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 0) > 0) break;
    if (!raw_send(fd, piece)) break;
    sent += piece.size();
  }
  return sent;
}

std::string first_line(int fd) {
  std::string reply(64, '\0');
  const ssize_t n = ::recv(fd, reply.data(), reply.size(), 0);
  reply.resize(n > 0 ? static_cast<size_t>(n) : 0);
  return reply.substr(0, reply.find("\r\n"));
}

struct Hostile {
  std::string dir;
  serve::Study study;
  std::unique_ptr<serve::StudyServer> server;
  int port = 0;
  std::mutex log_mutex;
  std::vector<std::string> log;
  explicit Hostile(const std::string& name, serve::ServerOptions o = {}) {
    dir = test::temp_dir(name);
    study = test::make_fake_study(dir, 1);
    o.port = 0;
    o.threads = 2;
    o.log = [this](const std::string& line) {
      std::lock_guard<std::mutex> lock(log_mutex);
      log.push_back(line);
    };
    server = std::make_unique<serve::StudyServer>(study, dir + "/study.sqlite", o);
    port = server->start();
  }
  // The ordinary request every test ends with: a participant joins.
  int join(const char* from = nullptr) {
    return raw_request(port, post("/api/participants", "{}"), 10000, from).status;
  }
  std::string post(const std::string& path, const std::string& body, const std::string& extra = "") {
    return "POST " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\n" +
           extra + "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body;
  }
};

serve::ServerOptions quick_deadlines() {
  serve::ServerOptions o;
  o.head_timeout_s = 1;
  o.body_timeout_s = 1;
  o.keep_alive_s = 1;
  return o;
}

// Row 3: trickling and silent connections cost a socket each, never a worker, and the
// deadline is for the whole head, not per read.
TEST(ServerHostileClients, SlowAndSilentConnectionsAreDroppedAtTheirDeadline) {
  serve::ServerOptions o = quick_deadlines();
  o.max_per_address = 40;
  Hostile h("hostile_slow", o);
  std::vector<int> slow, silent;
  for (int i = 0; i < 30; ++i) {
    slow.push_back(raw_connect(h.port));
    ASSERT_GE(slow.back(), 0);
    raw_send(slow.back(), "GET /healthz HTTP/1.1\r\nHo");
  }
  for (int i = 0; i < 30; ++i) silent.push_back(raw_connect(h.port, "127.0.0.3"));
  // Another client is served while they hold on, repeatedly, with two workers.
  for (int i = 0; i < 5; ++i) EXPECT_EQ(raw_get(h.port, "/api/study", "127.0.0.2").status, 200) << "probe " << i;
  // A byte every 300 ms does not extend the 1 s deadline of the head.
  for (int tick = 0; tick < 8; ++tick) {
    for (int fd : slow) raw_send(fd, "s");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  int dropped = 0;
  for (int fd : slow) dropped += test::raw_closed_within(fd, 100);
  EXPECT_EQ(dropped, 30) << "every trickling connection was closed at its deadline";
  for (int fd : silent) dropped += test::raw_closed_within(fd, 100);
  EXPECT_EQ(dropped, 60) << "and every silent one";
  for (int fd : slow) ::close(fd);
  for (int fd : silent) ::close(fd);
  EXPECT_EQ(h.join(), 201);
}

// Row 3: connections are capped per client address and in all (503 and close beyond).
TEST(ServerHostileClients, ConnectionsAreCappedPerAddressAndInAll) {
  serve::ServerOptions o;
  o.max_per_address = 8;
  o.max_connections = 20;
  Hostile h("hostile_caps", o);
  std::vector<int> held;
  for (const char* from : {"127.0.0.1", "127.0.0.3"})
    for (int i = 0; i < 8; ++i) held.push_back(raw_connect(h.port, from));
  const Reply per_address = raw_get(h.port, "/healthz", "127.0.0.1");
  EXPECT_EQ(per_address.status, 503) << "a ninth from 127.0.0.1";
  EXPECT_NE(per_address.body.find("too many connections"), std::string::npos);
  for (int i = 0; i < 4; ++i) held.push_back(raw_connect(h.port, "127.0.0.4"));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // all 20 accepted
  EXPECT_EQ(raw_get(h.port, "/healthz", "127.0.0.5").status, 503) << "the 21st in all";
  for (int fd : held) ::close(fd);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_EQ(h.join("127.0.0.5"), 201);
  EXPECT_EQ(h.join(), 201);
}

// Row 4: header bytes and header count are capped (431 and close); memory stays flat.
TEST(ServerHostileClients, HeaderBombsGet431) {
  Hostile h("hostile_headers");
  const double before = serve::process_rss_mb();
  for (int i = 0; i < 20; ++i) {
    const int fd = raw_connect(h.port);
    ASSERT_GE(fd, 0);
    raw_send(fd, "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n");
    const std::string line = "X-Filler: " + std::string(1000, 'a') + "\r\n";
    const size_t sent = send_until_answered(fd, line, 200u << 20);  // "200 MB of header lines"
    EXPECT_LT(sent, 4u << 20) << "the server answered long before";
    EXPECT_EQ(first_line(fd).substr(0, 12), "HTTP/1.1 431");
    ::close(fd);
  }
  EXPECT_LT(serve::process_rss_mb() - before, 40) << "20 header bombs of 2 MB each";
  std::string many = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n";
  for (int k = 0; k < 150; ++k) many += "X-" + std::to_string(k) + ": 1\r\n";
  EXPECT_EQ(raw_request(h.port, many + "\r\n").status, 431) << "150 header lines";
  EXPECT_EQ(h.join(), 201);
}

// Row 5: a chunked body is counted as it is read; 413 at the limit, not after reading it all.
TEST(ServerHostileClients, ChunkedBodiesAreCountedAgainstTheLimit) {
  Hostile h("hostile_chunked");
  const double before = serve::process_rss_mb();
  for (int i = 0; i < 5; ++i) {
    const int fd = raw_connect(h.port);
    ASSERT_GE(fd, 0);
    raw_send(fd, "POST /api/plays HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 "Transfer-Encoding: chunked\r\n\r\n");
    const std::string chunk = "1000\r\n" + std::string(4096, ' ') + "\r\n";
    const size_t sent = send_until_answered(fd, chunk, 300u << 20);  // "endless": up to 300 MB
    EXPECT_LT(sent, 4u << 20) << "the server answered at its 16 KiB limit, long before";
    EXPECT_EQ(first_line(fd).substr(0, 12), "HTTP/1.1 413");
    ::close(fd);
  }
  EXPECT_LT(serve::process_rss_mb() - before, 40);
  EXPECT_EQ(h.join(), 201);
}

// Rows 7 and 12: text that is not UTF-8, cut mid-character or carrying control characters gets
// a 400 naming the field, never a 5xx, and no log line can be forged.
TEST(ServerHostileClients, BadTextIs400AndLogLinesCannotBeForged) {
  Hostile h("hostile_text");
  const std::string long_key = std::string(63, 'a') + "\xc3\xa9";  // the 64-byte echo cuts 'é'
  const Reply unknown = raw_request(h.port, h.post("/api/participants", "{\"" + long_key + "\": 1}"));
  EXPECT_EQ(unknown.status, 400) << unknown.body;
  EXPECT_NE(unknown.js().value("error", "").find("unknown field"), std::string::npos) << unknown.body;
  EXPECT_EQ(raw_request(h.port, h.post("/api/participants", "{\"\xff\": 1}")).status, 400) << "not UTF-8 JSON";
  EXPECT_EQ(raw_get(h.port, "/%FF").status, 400);
  EXPECT_EQ(raw_get(h.port, "/api/study?%C3=1").status, 400);
  const Reply bad_value = raw_get(h.port, "/api/study?x=%FF");
  EXPECT_EQ(bad_value.status, 400);
  EXPECT_NE(bad_value.body.find("'x'"), std::string::npos) << "names the field: " << bad_value.body;
  EXPECT_EQ(raw_get(h.port, "/x%0aPOST%20/api/finish%20200").status, 404);
  EXPECT_EQ(raw_request(h.port, "GET /\x01\x7f HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n").status, 400);
  EXPECT_EQ(h.join(), 201);
  h.server->stop();
  std::lock_guard<std::mutex> lock(h.log_mutex);
  bool forged_escaped = false;
  for (const std::string& line : h.log) {
    for (char c : line) EXPECT_FALSE(static_cast<unsigned char>(c) < 0x20) << "a control character in: " << line;
    EXPECT_NE(line.rfind("POST /api/finish 200", 0), 0u) << "a forged line";
    forged_escaped |= line.find("/x\\x0aPOST /api/finish 200") != std::string::npos;
  }
  EXPECT_TRUE(forged_escaped) << "the newline is written as \\x0a";
}

// Row 9: one range per answer (several are ignored: the file once), 416 past the end.
TEST(ServerHostileClients, RangesCannotAmplifyOrPointPastTheEnd) {
  Hostile h("hostile_range");
  const std::string url = h.server->media_url(h.study.pairs[0].a);
  const std::string file = "video p00 Alpha";
  auto ranged = [&](const std::string& range) {
    return raw_request(h.port, "GET " + url + " HTTP/1.1\r\nHost: 127.0.0.1\r\nRange: " + range +
                                   "\r\nConnection: close\r\n\r\n");
  };
  std::string many = "bytes=0-10";
  for (int i = 0; i < 999; ++i) many += ",0-10";
  const Reply amplified = ranged(many);
  EXPECT_EQ(amplified.status, 200);
  EXPECT_EQ(amplified.body, file) << "the file once";
  const Reply past = ranged("bytes=100000-");
  EXPECT_EQ(past.status, 416);
  EXPECT_NE(past.head.find("Content-Range: bytes */" + std::to_string(file.size())), std::string::npos) << past.head;
  const Reply tail = ranged("bytes=-5");
  EXPECT_EQ(tail.status, 206);
  EXPECT_EQ(tail.body, "Alpha");
  const Reply clipped = ranged("bytes=6-1000");
  EXPECT_EQ(clipped.status, 206);
  EXPECT_EQ(clipped.body, "p00 Alpha");
  EXPECT_NE(clipped.head.find("Content-Range: bytes 6-14/15"), std::string::npos) << clipped.head;
}

// Row 10: state-changing requests from another origin, other media types, or a rebound name.
TEST(ServerHostileClients, CrossOriginAndRebindingRequestsAreRefused) {
  serve::ServerOptions o;
  o.allowed_hosts = {"study.example"};
  Hostile h("hostile_origin", o);
  const std::string self = "127.0.0.1:" + std::to_string(h.port);
  auto participants = [&](const std::string& head, const std::string& type = "application/json") {
    return raw_request(h.port, "POST /api/participants HTTP/1.1\r\n" + head + "Content-Type: " + type +
                                   "\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}").status;
  };
  EXPECT_EQ(participants("Host: " + self + "\r\n", "text/plain"), 415) << "a simple cross-site form type";
  EXPECT_EQ(participants("Host: " + self + "\r\nOrigin: http://evil.example\r\n"), 403);
  EXPECT_EQ(participants("Host: " + self + "\r\nSec-Fetch-Site: cross-site\r\n"), 403);
  EXPECT_EQ(participants("Host: attacker.example\r\n"), 403) << "DNS rebinding";
  EXPECT_EQ(raw_request(h.port, "GET /api/study HTTP/1.1\r\nHost: attacker.example:80\r\nConnection: close\r\n\r\n").status,
            403);
  EXPECT_EQ(participants("Host: " + self + "\r\nOrigin: http://" + self + "\r\n"), 201) << "same origin";
  EXPECT_EQ(participants("Host: localhost:" + std::to_string(h.port) + "\r\n"), 201);
  EXPECT_EQ(participants("Host: Study.Example\r\n"), 201) << "an allowed name";
  EXPECT_EQ(h.join(), 201);
}

// Row 13: ambiguous framing and repeated keys are refused; pipelined requests are all answered.
TEST(ServerHostileClients, AmbiguousFramingIsRefused) {
  Hostile h("hostile_framing", quick_deadlines());
  const std::string head = "POST /api/participants HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                           "Connection: close\r\n";
  EXPECT_EQ(raw_request(h.port, head + "Content-Length: 2\r\nContent-Length: 50\r\n\r\n{}").status, 400);
  EXPECT_EQ(raw_request(h.port, head + "Content-Length: 2\r\nContent-Length: 2\r\n\r\n{}").status, 400);
  EXPECT_EQ(raw_request(h.port, head + "Content-Length: -1\r\n\r\n{}", 3000).status, 400);
  EXPECT_EQ(raw_request(h.port, head + "Content-Length: 2\r\nTransfer-Encoding: chunked\r\n\r\n2\r\n{}\r\n0\r\n\r\n").status,
            400);
  EXPECT_EQ(raw_request(h.port, head + "Transfer-Encoding: gzip\r\n\r\n{}").status, 400);
  EXPECT_EQ(raw_request(h.port, head + "Transfer-Encoding: chunked\r\n\r\n2;ext=1\r\n{}\r\n0\r\nX-Trailer: 1\r\n\r\n").status,
            201) << "chunk extensions and trailers are valid HTTP/1.1";
  EXPECT_EQ(raw_request(h.port, h.post("/api/participants", "{\"a\":1,\"a\":2}")).status, 400) << "repeated key";
  const Reply twice = raw_get(h.port, "/api/study?a=1&a=2");
  EXPECT_EQ(twice.status, 400);
  EXPECT_NE(twice.body.find("more than once"), std::string::npos) << twice.body;
  const Reply pipelined = raw_request(
      h.port, "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\nGET /api/study HTTP/1.1\r\nHost: 127.0.0.1\r\n"
              "Connection: close\r\n\r\n");
  EXPECT_EQ(pipelined.status, 200);
  EXPECT_NE(pipelined.body.find("HTTP/1.1 200"), std::string::npos) << "the second answer follows the first";
  EXPECT_NE(pipelined.body.find("\"title\""), std::string::npos);
  EXPECT_EQ(h.join(), 201);
}

// Row 2: every secret (stream ids, tokens, codes) comes from secret.h: 128 bits, no repeats,
// every bit position set about half the time.
TEST(ServerHostileClients, SecretsAre128RandomBits) {
  std::set<std::string> seen;
  std::vector<int> ones(128, 0);
  for (int i = 0; i < 2000; ++i) {
    const std::string id = serve::random_hex(16);
    ASSERT_EQ(id.size(), 32u);
    seen.insert(id);
    for (int d = 0; d < 32; ++d) {
      const int v = std::stoi(id.substr(static_cast<size_t>(d), 1), nullptr, 16);
      for (int b = 0; b < 4; ++b) ones[static_cast<size_t>(4 * d + b)] += (v >> b) & 1;
    }
  }
  EXPECT_EQ(seen.size(), 2000u);
  for (int n : ones) {
    EXPECT_GT(n, 850);  // 1000 expected; 850 is ~6.7 standard deviations below
    EXPECT_LT(n, 1150);
  }
  EXPECT_EQ(serve::random_token().size(), 32u);
}

}  // namespace
