// The study server over loopback: the API rules, resume, restart on the same
// database, a SIGKILLed `codetalker study serve`, path traversal, request
// validation. Every request goes to 127.0.0.1 on a port the kernel picked.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "codetalker/io/error.h"
#include "codetalker/serve/report.h"
#include "codetalker/serve/server.h"
#include "codetalker/serve/store.h"
#include "study_fixture.h"
#include "raw_http.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using nlohmann::json;
namespace fs = std::filesystem;

using codetalker::test::raw_get;
using codetalker::test::raw_request;
using codetalker::test::Reply;

class Api {
 public:
  explicit Api(int port) : cli_("127.0.0.1", port) {
    cli_.set_connection_timeout(5, 0);
    cli_.set_read_timeout(10, 0);
  }
  Reply post(const std::string& path, const json& body) { return post_raw(path, body.dump()); }
  Reply post_raw(const std::string& path, const std::string& body, const char* type = "application/json") {
    auto res = cli_.Post(path.c_str(), body, type);
    return res ? Reply{res->status, "", res->body} : Reply{};
  }
  Reply get(const std::string& path) {
    auto res = cli_.Get(path.c_str());
    return res ? Reply{res->status, "", res->body} : Reply{};
  }
  json join() {
    Reply r = post("/api/participants", json::object());
    EXPECT_EQ(r.status, 201) << r.body;
    return r.js();
  }
  int play(const std::string& token, const std::string& pair, const char* side) {
    return post("/api/plays", {{"token", token}, {"pair", pair}, {"side", side}}).status;
  }
  int answer(const std::string& token, const std::string& pair, int q, const char* choice) {
    return post("/api/answers", {{"token", token}, {"pair", pair}, {"question", q}, {"choice", choice}}).status;
  }

 private:
  httplib::Client cli_;
};

struct Fixture {
  std::string dir;
  serve::Study study;
  std::string db;
  std::unique_ptr<serve::StudyServer> server;
  int port = 0;
  Fixture(const std::string& name, int pairs, int max_plays = 2) {
    dir = test::temp_dir(name);
    study = test::make_fake_study(dir, pairs, max_plays);
    db = dir + "/study.sqlite";
    start();
  }
  void start() {
    serve::ServerOptions o;
    o.port = 0;
    o.threads = 4;
    server = std::make_unique<serve::StudyServer>(study, db, o);
    port = server->start();
  }
  void restart() {
    server.reset();
    start();
  }
};

TEST(StudyServer, HealthPageAndStudy) {
  Fixture f("serve_health", 2);
  Api api(f.port);
  EXPECT_EQ(api.get("/healthz").js()["ok"], true);
  const Reply page = api.get("/");
  EXPECT_EQ(page.status, 200);
  EXPECT_NE(page.body.find("study.js"), std::string::npos);
  EXPECT_EQ(api.get("/study.js").status, 200);
  EXPECT_EQ(api.get("/study.css").status, 200);
  const json s = api.get("/api/study").js();
  EXPECT_EQ(s["title"], "Fixture study");
  EXPECT_EQ(s["pairs"], 2);
  EXPECT_EQ(s["max_plays"], 2);
  EXPECT_EQ(s["questions"].size(), 2u);
}

TEST(StudyServer, RandomOrderAndPlacementPerParticipant) {
  Fixture f("serve_order", 4);
  Api api(f.port);
  std::map<std::string, std::set<std::string>> videos;  // pair -> its two URLs
  for (const auto& p : f.study.pairs) videos[p.id] = {f.server->media_url(p.a), f.server->media_url(p.b)};
  std::set<std::string> tokens, orders;
  int a_on_left = 0, b_on_left = 0;
  for (int i = 0; i < 40; ++i) {
    const json p = api.join();
    const std::string token = p["token"];
    EXPECT_TRUE(serve::valid_token(token)) << token;
    tokens.insert(token);
    std::set<std::string> seen;
    std::string order;
    for (const auto& pr : p["pairs"]) {
      const std::string id = pr["id"];
      seen.insert(id);
      order += id + ",";
      EXPECT_EQ(videos[id], (std::set<std::string>{pr["left"], pr["right"]}));
      const std::string left = pr["left"];
      (left == f.server->media_url(f.study.pairs[std::stoul(id.substr(1))].a) ? a_on_left : b_on_left)++;
    }
    EXPECT_EQ(seen.size(), 4u);
    orders.insert(order);
  }
  EXPECT_EQ(tokens.size(), 40u);
  EXPECT_GT(orders.size(), 5u);  // 24 orders; 40 participants in at most 5 of them: p < 1e-20
  EXPECT_GT(a_on_left, 30);      // 160 placements, each 50/50
  EXPECT_GT(b_on_left, 30);
  // Video URLs do not tell the methods apart.
  for (const auto& [id, urls] : videos)
    for (const auto& u : urls) {
      EXPECT_EQ(u.find("Alpha"), std::string::npos);
      EXPECT_EQ(u.find("_a"), std::string::npos);
      EXPECT_EQ(u.find("_b"), std::string::npos);
    }
}

TEST(StudyServer, PlayLimitsAnswerRulesAndFinish) {
  Fixture f("serve_rules", 2, 2);
  Api api(f.port);
  const json p = api.join();
  const std::string t = p["token"];
  const std::string first = p["pairs"][0]["id"], second = p["pairs"][1]["id"];
  EXPECT_EQ(api.answer(t, first, 0, "left"), 412);  // nothing played
  EXPECT_EQ(api.play(t, first, "left"), 200);
  EXPECT_EQ(api.answer(t, first, 0, "left"), 412);  // only one of the two
  EXPECT_EQ(api.play(t, first, "right"), 200);
  EXPECT_EQ(api.answer(t, first, 0, "left"), 200);
  EXPECT_EQ(api.answer(t, first, 0, "right"), 409);  // one answer per question
  EXPECT_EQ(api.answer(t, first, 0, "left"), 409);
  EXPECT_EQ(api.play(t, first, "left"), 200);        // second play: the limit
  EXPECT_EQ(api.play(t, first, "left"), 429);
  EXPECT_EQ(api.play(t, first, "left"), 429);
  EXPECT_EQ(api.play(t, first, "right"), 200);
  EXPECT_EQ(api.play(t, first, "right"), 429);
  EXPECT_EQ(api.play(t, "nosuchpair", "left"), 404);
  EXPECT_EQ(api.play(std::string(32, '0'), first, "left"), 404);
  EXPECT_EQ(api.post("/api/finish", {{"token", t}}).status, 412);  // unanswered questions
  EXPECT_EQ(api.answer(t, first, 1, "right"), 200);
  EXPECT_EQ(api.play(t, second, "left"), 200);
  EXPECT_EQ(api.play(t, second, "right"), 200);
  EXPECT_EQ(api.answer(t, second, 0, "right"), 200);
  EXPECT_EQ(api.answer(t, second, 1, "left"), 200);
  const Reply fin = api.post("/api/finish", {{"token", t}});
  ASSERT_EQ(fin.status, 200) << fin.body;
  const std::string code = fin.js()["code"];
  EXPECT_EQ(code.size(), 14u);
  EXPECT_EQ(api.post("/api/finish", {{"token", t}}).js()["code"], code);  // idempotent
  EXPECT_EQ(api.play(t, second, "left"), 409);  // finished
  const json state = api.get("/api/participants/" + t).js();
  EXPECT_EQ(state["finished"], true);
  EXPECT_EQ(state["code"], code);
  // Another participant's counters are their own.
  const json q = api.join();
  EXPECT_EQ(api.play(q["token"], first, "left"), 200);
}

TEST(StudyServer, ConcurrentDuplicateAnswersStoreOne) {
  Fixture f("serve_race", 1);
  Api setup(f.port);
  const json p = setup.join();
  const std::string t = p["token"], pair = p["pairs"][0]["id"];
  ASSERT_EQ(setup.play(t, pair, "left"), 200);
  ASSERT_EQ(setup.play(t, pair, "right"), 200);
  std::atomic<int> ok{0}, conflict{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < 8; ++i)
    threads.emplace_back([&, i] {
      Api api(f.port);
      const int s = api.answer(t, pair, 0, i % 2 ? "left" : "right");
      (s == 200 ? ok : conflict)++;
      EXPECT_TRUE(s == 200 || s == 409) << s;
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(ok.load(), 1);
  EXPECT_EQ(conflict.load(), 7);
}

TEST(StudyServer, ResumeAndRestartWithTheSameDatabase) {
  Fixture f("serve_resume", 3);
  std::string t, first;
  {
    Api api(f.port);
    const json p = api.join();
    t = p["token"];
    first = p["pairs"][0]["id"];
    ASSERT_EQ(api.play(t, first, "left"), 200);
    ASSERT_EQ(api.play(t, first, "right"), 200);
    ASSERT_EQ(api.play(t, first, "right"), 200);
    ASSERT_EQ(api.answer(t, first, 0, "right"), 200);
    const json s = api.get("/api/participants/" + t).js();
    for (size_t i = 0; i < 3; ++i)
      for (const char* k : {"id", "left", "right"}) EXPECT_EQ(s["pairs"][i][k], p["pairs"][i][k]);
    EXPECT_EQ(s["pairs"][0]["plays"]["right"], 2);
    EXPECT_EQ(s["pairs"][0]["answers"][0], "right");
    EXPECT_TRUE(s["pairs"][0]["answers"][1].is_null());
    EXPECT_EQ(api.get("/api/participants/" + std::string(32, 'a')).status, 404);
    EXPECT_EQ(api.get("/api/participants/xyz").status, 404);
    EXPECT_EQ(api.get("/api/participants/" + t + "0").status, 404);
  }
  f.restart();  // the server object is destroyed and a new one opens the same file
  Api api(f.port);
  const json s = api.get("/api/participants/" + t).js();
  ASSERT_EQ(s["pairs"].size(), 3u);
  EXPECT_EQ(s["pairs"][0]["id"], first);
  EXPECT_EQ(s["pairs"][0]["plays"]["left"], 1);
  EXPECT_EQ(s["pairs"][0]["plays"]["right"], 2);
  EXPECT_EQ(s["pairs"][0]["answers"][0], "right");
  EXPECT_EQ(api.answer(t, first, 0, "left"), 409);   // still answered
  EXPECT_EQ(api.play(t, first, "right"), 429);        // still counted
  EXPECT_EQ(api.answer(t, first, 1, "left"), 200);
  // A changed study refuses the old database.
  serve::Study other = f.study;
  other.pairs.pop_back();
  f.server.reset();
  EXPECT_THROW(serve::StudyServer(other, f.db), FormatError);
}

TEST(StudyServer, OnlyListedVideosAreServed) {
  Fixture f("serve_traversal", 1);
  const std::string url = f.server->media_url(f.study.pairs[0].a);
  const Reply ok = raw_get(f.port, url);
  EXPECT_EQ(ok.status, 200);
  EXPECT_EQ(ok.body, "video p00 Alpha");
  // Range requests (what a <video> element sends).
  const Reply range = raw_request(f.port, "GET " + url + " HTTP/1.1\r\nHost: 127.0.0.1\r\nRange: bytes=6-8\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(range.status, 206);
  EXPECT_EQ(range.body, "p00");
  const std::string listed = url.substr(std::string("/media/").size());
  for (const std::string& path : std::vector<std::string>{"/media/../study.yaml", "/media/%2e%2e/study.yaml", "/media/%2E%2E%2Fstudy.yaml", "/%2e%2e/%2e%2e/etc/passwd",
        "/../../etc/passwd", "/media/..%2f..%2fetc%2fpasswd", "//etc/passwd", "/etc/passwd", "/media//etc/passwd",
        "/media/%2fetc%2fpasswd", "/study.yaml", "/videos/p00_a.mp4", "/media/videos/p00_a.mp4", "/media/",
        "/media", "/videos/", "/media/0123456789abcdef.mp4", "/media/" + listed + "/../study.yaml",
        "/media/./" + listed, "/media/" + listed + "%00.txt", "/index.html/../study.yaml"}) {
    const Reply r = raw_get(f.port, path);
    EXPECT_TRUE(r.status == 404 || r.status == 400) << path << " -> " << r.status;
    EXPECT_EQ(r.body.find("pairs"), std::string::npos) << path;
    EXPECT_EQ(r.body.find("root:"), std::string::npos) << path;
    EXPECT_EQ(r.body.find("video p00"), std::string::npos) << path;
  }
  // Absolute-form request targets.
  for (const std::string& target :
       std::vector<std::string>{"http://127.0.0.1/study.yaml", "file:///etc/passwd", f.dir + "/study.yaml"}) {
    const Reply abs = raw_request(f.port, "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
    EXPECT_TRUE(abs.status == 404 || abs.status == 400) << target << " -> " << abs.status;
    EXPECT_EQ(abs.body.find("pairs"), std::string::npos) << target;
  }
  EXPECT_EQ(raw_request(f.port, "DELETE /api/participants HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n").status, 405);
}

TEST(StudyServer, RequestBodiesAreValidated) {
  Fixture f("serve_json", 1);
  Api api(f.port);
  const json p = api.join();
  const std::string t = p["token"], pair = p["pairs"][0]["id"];
  EXPECT_EQ(api.post_raw("/api/plays", "{not json").status, 400);
  EXPECT_EQ(api.post_raw("/api/plays", "[1,2]").status, 400);
  EXPECT_EQ(api.post_raw("/api/plays", "").status, 400);
  EXPECT_EQ(api.post("/api/plays", {{"token", t}, {"pair", pair}}).status, 400);                          // missing
  EXPECT_EQ(api.post("/api/plays", {{"token", t}, {"pair", pair}, {"side", "up"}}).status, 400);          // bad side
  EXPECT_EQ(api.post("/api/plays", {{"token", t}, {"pair", pair}, {"side", 1}}).status, 400);             // type
  EXPECT_EQ(api.post("/api/plays", {{"token", t}, {"pair", pair}, {"side", "left"}, {"x", 1}}).status, 400);  // extra
  EXPECT_EQ(api.post("/api/plays", {{"token", t}, {"pair", std::string(300, 'p')}, {"side", "left"}}).status, 400);
  EXPECT_EQ(api.post("/api/answers", {{"token", t}, {"pair", pair}, {"question", 7}, {"choice", "left"}}).status, 400);
  EXPECT_EQ(api.post("/api/answers", {{"token", t}, {"pair", pair}, {"question", "0"}, {"choice", "left"}}).status, 400);
  EXPECT_EQ(api.post("/api/answers", {{"token", t}, {"pair", pair}, {"question", 0.5}, {"choice", "left"}}).status, 400);
  EXPECT_EQ(api.post_raw("/api/plays", json{{"token", t}, {"pair", pair}, {"side", "left"}}.dump(), "text/plain").status, 415);
  const std::string huge = json{{"token", t}, {"pair", std::string(40000, 'x')}, {"side", "left"}}.dump();
  EXPECT_EQ(api.post_raw("/api/plays", huge).status, 413);
  EXPECT_EQ(api.post_raw("/api/participants", "{\"a\":1}").status, 400);
  // None of it counted a play.
  EXPECT_EQ(api.get("/api/participants/" + t).js()["pairs"][0]["plays"]["left"], 0);
}

TEST(StudyServer, ParticipantLimit) {
  const std::string dir = test::temp_dir("serve_full");
  const serve::Study s = test::make_fake_study(dir, 1);
  serve::ServerOptions o;
  o.port = 0;
  o.max_participants = 2;
  serve::StudyServer server(s, dir + "/db.sqlite", o);
  Api api(server.start());
  api.join();
  api.join();
  EXPECT_EQ(api.post("/api/participants", json::object()).status, 503);
}

TEST(StudyServer, SecondServerOnTheSamePortIsRefused) {
  Fixture f("serve_port", 1);
  serve::ServerOptions o;
  o.port = f.port;
  serve::StudyServer second(f.study, f.dir + "/other.sqlite", o);
  EXPECT_THROW(second.bind(), Error);
}

TEST(StudyServer, DefaultHostIsLoopback) { EXPECT_EQ(serve::ServerOptions{}.host, "127.0.0.1"); }

// Starts `codetalker study serve --port 0` and reads the port from its first stdout line.
struct Child {
  pid_t pid = -1;
  int port = 0;
  Child(const std::string& study, const std::string& db) {
    int out[2];
    if (::pipe(out) != 0) return;
    pid = ::fork();
    if (pid == 0) {
      ::dup2(out[1], 1);
      ::close(out[0]);
      ::close(out[1]);
      const int null = ::open("/dev/null", O_WRONLY);
      ::dup2(null, 2);
      const std::string cli = test::cli_path();
      ::execl(cli.c_str(), cli.c_str(), "-q", "study", "serve", "--study", study.c_str(), "--db", db.c_str(),
              "--port", "0", static_cast<char*>(nullptr));
      ::_exit(127);
    }
    ::close(out[1]);
    std::string line;
    for (int i = 0; i < 300 && line.find('\n') == std::string::npos; ++i) {  // at most 30 s
      pollfd pfd{out[0], POLLIN, 0};
      if (::poll(&pfd, 1, 100) > 0) {
        char buf[256];
        const ssize_t n = ::read(out[0], buf, sizeof buf);
        if (n <= 0) break;
        line.append(buf, static_cast<size_t>(n));
      }
    }
    ::close(out[0]);
    const size_t colon = line.rfind(':');
    if (line.rfind("listening on http://127.0.0.1:", 0) == 0 && colon != std::string::npos)
      port = std::atoi(line.c_str() + colon + 1);
  }
  void kill9() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      int status = 0;
      ::waitpid(pid, &status, 0);
      EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
      pid = -1;
    }
  }
  ~Child() { kill9(); }
};

TEST(StudyServer, SigkilledServerLosesNoAcknowledgedAnswer) {
  if (test::cli_path().empty()) GTEST_SKIP() << "built without the codetalker CLI (CODETALKER_WITH_TORCH=OFF)";
  const std::string dir = test::temp_dir("serve_kill");
  const serve::Study s = test::make_fake_study(dir, 2);
  const std::string yaml = dir + "/study.yaml", db = dir + "/study.sqlite";
  std::string t;
  std::vector<std::string> order;
  {
    Child c(yaml, db);
    ASSERT_GT(c.port, 0) << "codetalker study serve did not print its port";
    Api api(c.port);
    const json p = api.join();
    t = p["token"];
    for (const auto& pr : p["pairs"]) order.push_back(pr["id"]);
    ASSERT_EQ(api.play(t, order[0], "left"), 200);
    ASSERT_EQ(api.play(t, order[0], "right"), 200);
    ASSERT_EQ(api.answer(t, order[0], 0, "left"), 200);
    ASSERT_EQ(api.answer(t, order[0], 1, "right"), 200);
    ASSERT_EQ(api.play(t, order[1], "left"), 200);
    c.kill9();  // no shutdown, no checkpoint: only the WAL holds the commits
  }
  EXPECT_TRUE(fs::exists(db + "-wal"));
  Child c(yaml, db);
  ASSERT_GT(c.port, 0);
  Api api(c.port);
  const json st = api.get("/api/participants/" + t).js();
  ASSERT_EQ(st["pairs"].size(), 2u);
  EXPECT_EQ(st["pairs"][0]["id"], order[0]);
  EXPECT_EQ(st["pairs"][0]["answers"], json::array({"left", "right"}));
  EXPECT_EQ(st["pairs"][1]["plays"]["left"], 1);
  EXPECT_EQ(st["pairs"][1]["plays"]["right"], 0);
  ASSERT_EQ(api.play(t, order[1], "right"), 200);
  ASSERT_EQ(api.answer(t, order[1], 0, "left"), 200);
  ASSERT_EQ(api.answer(t, order[1], 1, "left"), 200);
  EXPECT_EQ(api.post("/api/finish", {{"token", t}}).status, 200);
  c.kill9();
  // The report reads the killed server's database.
  serve::StudyStore::Options ro;
  ro.read_only = true;
  serve::StudyStore store(s, db, ro);
  const serve::StudyReport r = serve::analyse_study(s, store.data(), 0);
  EXPECT_EQ(r.participants_kept, 1);
  EXPECT_EQ(r.rows[0].judgements, 2);
  EXPECT_EQ(r.rows[1].judgements, 2);
}

}  // namespace
