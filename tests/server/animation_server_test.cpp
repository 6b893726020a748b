// `codetalker serve`'s library over loopback with the bundled model: the answers equal the
// in-process API's, every limit gives its status, streams equal an in-process Stream, stop()
// lets a request in flight finish, and a bounded loop of malformed requests leaves it serving.
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <set>
#include <thread>

#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/export/gltf.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/render/video.h"
#include "codetalker/serve/animation_server.h"
#include "bundled_model.h"
#include "raw_http.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using nlohmann::json;
namespace fs = std::filesystem;
using test::raw_request;
using test::Reply;

using test::bundled;
using test::bundled_options;

// One model and one spoken sentence for every test (loading takes a while).
struct Shared {
  Animator model{bundled_options()};
  Face face = load_face(bundled("models/synth_face.ply"));
  std::vector<float> speech;  // 16 kHz
  std::string wav_bytes;
  Shared() {
    data::synth::Voice v;
    v.name = "en+m3";
    speech = data::synth::synthesize("Speech driven facial animation.", v).samples;
    const std::string path = test::temp_dir("serve-audio") + "/speech.wav";
    io::write_wav(path, speech, 16000);
    const auto b = io::read_file(path);
    wav_bytes.assign(b.begin(), b.end());
    speech = load_audio(path);  // what the server decodes (PCM16 rounding included)
  }
};
Shared& shared() {
  static Shared s;
  return s;
}

struct Server {
  std::unique_ptr<serve::AnimationServer> server;
  int port = 0;
  std::unique_ptr<httplib::Client> client;
  explicit Server(serve::AnimationServerOptions o = {}) {
    o.port = 0;
    server = std::make_unique<serve::AnimationServer>(shared().model, shared().face, o);
    port = server->start();
    client = std::make_unique<httplib::Client>("127.0.0.1", port);
    client->set_read_timeout(120, 0);
  }
};

std::vector<float> npy_floats(const std::string& body, int64_t* rows = nullptr) {
  const io::Array a = io::read_npy_bytes(reinterpret_cast<const uint8_t*>(body.data()), body.size(), "reply.npy");
  if (rows) *rows = a.shape.at(0);
  return a.to_floats();
}

std::string error_of(const httplib::Result& r) {
  return r ? json::parse(r->body, nullptr, false).value("error", std::string("(no error field)")) : "(no reply)";
}

TEST(AnimationServer, HealthAndModels) {
  Server s;
  auto h = s.client->Get("/healthz");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  EXPECT_EQ(h->body, "ok");
  auto m = s.client->Get("/v1/models");
  ASSERT_TRUE(m);
  const json j = json::parse(m->body);
  EXPECT_EQ(j["vertices"], shared().model.vertex_dim() / 3);
  EXPECT_EQ(j["fps"], shared().model.fps());
  EXPECT_EQ(j["conditions"].get<std::vector<std::string>>(), shared().model.conditions());
  EXPECT_EQ(j["dataset"], "vocaset");
}

TEST(AnimationServer, AnimateEqualsTheLibrary) {
  Server s;
  const auto& sh = shared();
  const std::string cond = sh.model.conditions().at(1);
  const Animation want = sh.model.animate(sh.speech, sh.face.vertices, {cond});
  auto r = s.client->Post(("/v1/animate?condition=" + cond).c_str(), sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  int64_t rows = 0;
  EXPECT_EQ(npy_floats(r->body, &rows), want.vertices);
  EXPECT_EQ(rows, want.frames);
  EXPECT_EQ(r->get_header_value("X-Frames"), std::to_string(want.frames));

  // json: the same numbers
  auto j = s.client->Post(("/v1/animate?format=json&condition=" + cond).c_str(), sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(j);
  ASSERT_EQ(j->status, 200);
  const json body = json::parse(j->body);
  ASSERT_EQ(body["frames"], want.frames);
  EXPECT_EQ(body["vertices"][want.frames - 1].get<std::vector<float>>(),
            std::vector<float>(want.vertices.end() - want.vertex_dim, want.vertices.end()));

  // glb: the exporter's file of the same frames on the server's face
  auto g = s.client->Post(("/v1/animate?format=glb&condition=" + cond).c_str(), sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(g);
  ASSERT_EQ(g->status, 200) << g->body;
  EXPECT_EQ(g->get_header_value("Content-Type"), "model/gltf-binary");
  exporter::GlbInput in;
  in.base = sh.face.vertices;
  in.faces = sh.face.faces;
  in.frames = want.vertices.data();
  in.num_frames = want.frames;
  in.fps = want.fps;
  EXPECT_TRUE(g->body == exporter::glb_bytes(in)) << "the glb differs from the exporter's";

  // style interpolation and another mode are what the library gives for them
  const Animation mixed =
      sh.model.with_mode(EngineMode::Cached).animate(sh.speech, sh.face.vertices, {cond, sh.model.conditions().at(2), 0.25});
  auto m = s.client->Post(("/v1/animate?mode=cached&style_weight=0.25&condition=" + cond +
                           "&condition2=" + sh.model.conditions().at(2)).c_str(),
                          sh.wav_bytes, "application/octet-stream");
  ASSERT_TRUE(m);
  ASSERT_EQ(m->status, 200) << m->body;
  EXPECT_EQ(npy_floats(m->body), mixed.vertices);
}

TEST(AnimationServer, MultipartTemplateIsTheFaceAnimated) {
  Server s;
  const auto& sh = shared();
  std::vector<float> moved = sh.face.vertices;
  for (size_t i = 0; i < moved.size(); i += 3) moved[i] += 0.01f;  // shifted 1 cm in x
  const auto npy = io::npy_bytes(io::Array::from_floats(moved, {static_cast<int64_t>(moved.size() / 3), 3}));
  httplib::MultipartFormDataItems items = {
      {"audio", sh.wav_bytes, "speech.wav", "audio/wav"},
      {"template", std::string(npy.begin(), npy.end()), "face.npy", "application/octet-stream"}};
  auto r = s.client->Post("/v1/animate", items);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  const Animation want = sh.model.animate(sh.speech, moved, {sh.model.conditions().front()});
  EXPECT_EQ(npy_floats(r->body), want.vertices);

  httplib::MultipartFormDataItems no_audio = {{"template", std::string(npy.begin(), npy.end()), "face.npy", ""}};
  auto e = s.client->Post("/v1/animate", no_audio);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->status, 400);
  EXPECT_NE(error_of(e).find("no part 'audio'"), std::string::npos) << error_of(e);
  httplib::MultipartFormDataItems bad_face = {{"audio", sh.wav_bytes, "a.wav", ""}, {"template", "ply\n", "face.ply", ""}};
  auto f = s.client->Post("/v1/animate", bad_face);
  ASSERT_TRUE(f);
  EXPECT_EQ(f->status, 400);
  EXPECT_NE(error_of(f).find("the uploaded template"), std::string::npos) << error_of(f);
  EXPECT_EQ(error_of(f).find("codetalker-serve-"), std::string::npos) << "a server path leaked: " << error_of(f);
}

TEST(AnimationServer, Mp4IsAVideoOfTheClip) {
  Server s;
  const auto& sh = shared();
  auto r = s.client->Post("/v1/animate?format=mp4", sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(r->get_header_value("Content-Type"), "video/mp4");
  const std::string path = test::temp_dir("serve-mp4") + "/reply.mp4";
  io::write_file_atomic(path, r->body.data(), r->body.size());
  const render::VideoProbe p = render::probe_video(path);
  EXPECT_EQ(p.video_frames, std::stoll(r->get_header_value("X-Frames")));
  EXPECT_TRUE(p.has_audio);
}

TEST(AnimationServer, BadRequestsGetTheirStatus) {
  serve::AnimationServerOptions o;
  o.max_body = 256 * 1024;
  o.max_seconds = 1.0;
  Server s(o);
  const auto& sh = shared();
  auto post = [&](const std::string& path, const std::string& body, const char* type) {
    return s.client->Post(path.c_str(), body, type);
  };
  // the clip is ~2 s: over max_seconds
  auto longer = post("/v1/animate", sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(longer);
  EXPECT_EQ(longer->status, 413);
  EXPECT_NE(error_of(longer).find("limit of 1"), std::string::npos) << error_of(longer);

  std::vector<float> short_clip(sh.speech.begin(), sh.speech.begin() + 12000);
  const std::string wav = test::temp_dir("serve-bad") + "/short.wav";
  io::write_wav(wav, short_clip, 16000);
  const auto wb = io::read_file(wav);
  const std::string short_wav(wb.begin(), wb.end());

  auto unknown = post("/v1/animate?condition=Nobody", short_wav, "audio/wav");
  ASSERT_TRUE(unknown);
  EXPECT_EQ(unknown->status, 400);
  EXPECT_NE(error_of(unknown).find(sh.model.conditions().front()), std::string::npos) << "lists the valid ones";

  auto weight = post("/v1/animate?style_weight=2&condition2=" + sh.model.conditions().at(1), short_wav, "audio/wav");
  ASSERT_TRUE(weight);
  EXPECT_EQ(weight->status, 400);
  auto param = post("/v1/animate?colour=red", short_wav, "audio/wav");
  ASSERT_TRUE(param);
  EXPECT_EQ(param->status, 400);
  EXPECT_NE(error_of(param).find("colour"), std::string::npos);
  auto mode = post("/v1/animate?mode=fast", short_wav, "audio/wav");
  ASSERT_TRUE(mode);
  EXPECT_EQ(mode->status, 400);
  auto format = post("/v1/animate?format=gif", short_wav, "audio/wav");
  ASSERT_TRUE(format);
  EXPECT_EQ(format->status, 400);

  auto garbage = post("/v1/animate", std::string(5000, 'x'), "audio/wav");
  ASSERT_TRUE(garbage);
  EXPECT_EQ(garbage->status, 400);
  EXPECT_NE(error_of(garbage).find("cannot decode audio"), std::string::npos) << error_of(garbage);
  auto truncated = post("/v1/animate", short_wav.substr(0, 30), "audio/wav");
  ASSERT_TRUE(truncated);
  EXPECT_EQ(truncated->status, 400);
  auto empty = post("/v1/animate", "", "audio/wav");
  ASSERT_TRUE(empty);
  EXPECT_EQ(empty->status, 400);
  auto tiny = post("/v1/animate", short_wav.substr(0, 44 + 200), "audio/wav");
  ASSERT_TRUE(tiny);
  EXPECT_EQ(tiny->status, 400);

  auto json_body = post("/v1/animate", "{}", "application/json");
  ASSERT_TRUE(json_body);
  EXPECT_EQ(json_body->status, 415);
  auto big = post("/v1/animate", std::string(300 * 1024, '\0'), "audio/wav");
  ASSERT_TRUE(big);
  EXPECT_EQ(big->status, 413);

  const Reply multipart = raw_request(
      s.port, "POST /v1/animate HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: multipart/form-data; "
              "boundary=zz\r\nContent-Length: 16\r\n\r\n--zz\r\nbroken\r\n\r\n");
  EXPECT_EQ(multipart.status, 400);

  auto ok = post("/v1/animate", short_wav, "audio/wav");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200) << "a valid request still works after all that";
  EXPECT_EQ(raw_request(s.port, "PUT /v1/animate HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n").status, 405);
  EXPECT_EQ(test::raw_get(s.port, "/v1/streams/0123").status, 404);
}

TEST(AnimationServer, BusyWorkersAnswer429AndStopLetsTheRequestFinish) {
  serve::AnimationServerOptions o;
  o.workers = 1;
  o.queue = 0;
  Server s(o);
  const auto& sh = shared();
  // a long clip keeps the one worker busy: the sentence 8 times
  std::vector<float> longer;
  for (int i = 0; i < 8; ++i) longer.insert(longer.end(), sh.speech.begin(), sh.speech.end());
  const std::string wav = test::temp_dir("serve-busy") + "/long.wav";
  io::write_wav(wav, longer, 16000);
  const auto wb = io::read_file(wav);
  const std::string long_wav(wb.begin(), wb.end());
  std::atomic<int> first_status{0};
  std::thread first([&] {
    httplib::Client c("127.0.0.1", s.port);
    c.set_read_timeout(300, 0);
    auto r = c.Post("/v1/animate?mode=reference", long_wav, "audio/wav");
    first_status = r ? r->status : -1;
  });
  // wait until the first request holds the worker
  bool busy = false;
  for (int i = 0; i < 3000 && !busy; ++i) {
    auto st = s.client->Get("/v1/status");
    busy = st && json::parse(st->body)["running"] == 1;
    if (!busy) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_TRUE(busy) << "the first request never started";
  auto second = s.client->Post("/v1/animate", sh.wav_bytes, "audio/wav");
  ASSERT_TRUE(second);
  EXPECT_EQ(second->status, 429);
  s.server->stop();  // while the first is computing
  first.join();
  EXPECT_EQ(first_status.load(), 200) << "stop() let the request in flight finish";
  EXPECT_EQ(test::raw_get(s.port, "/healthz").status, 0) << "and then accepts no more connections";
}

TEST(AnimationServer, StreamEqualsAnInProcessStream) {
  serve::AnimationServerOptions o;
  o.max_streams = 1;
  Server s(o);
  const auto& sh = shared();
  const std::string cond = sh.model.conditions().at(3);
  Stream local = sh.model.stream(sh.face.vertices.data(), sh.face.vertices.size(), {cond});
  std::vector<float> want = local.push(sh.speech.data(), sh.speech.size());
  const std::vector<float> rest = local.finish();
  want.insert(want.end(), rest.begin(), rest.end());

  auto open = s.client->Post(("/v1/streams?condition=" + cond).c_str(), "", "application/octet-stream");
  ASSERT_TRUE(open);
  ASSERT_EQ(open->status, 201) << open->body;
  const json info = json::parse(open->body);
  const std::string id = info["id"];
  const int64_t dim = info["vertex_dim"];
  EXPECT_GT(info["latency_s"].get<double>(), 0.0);
  auto full = s.client->Post("/v1/streams", "", "application/octet-stream");
  ASSERT_TRUE(full);
  EXPECT_EQ(full->status, 429) << "max_streams = 1";

  // PCM as s16le, sent in pieces of uneven size (one of them an odd byte count, carried over)
  std::string pcm(sh.speech.size() * 2, '\0');
  std::vector<float> sent(sh.speech.size());
  for (size_t i = 0; i < sh.speech.size(); ++i) {
    const int16_t v = static_cast<int16_t>(std::lround(std::clamp(sh.speech[i], -1.0f, 32767 / 32768.0f) * 32768));
    std::memcpy(&pcm[2 * i], &v, 2);
    sent[i] = v / 32768.0f;
  }
  ASSERT_EQ(sent, sh.speech) << "the clip is PCM16 already: s16le carries it exactly";
  std::vector<float> got;
  int64_t next = 0;
  size_t at = 0;
  const size_t pieces[] = {3200, 777, 16000, 5000};
  for (int k = 0; at < pcm.size(); ++k) {
    size_t n = std::min(pieces[k % 4] * 2, pcm.size() - at);
    auto r = s.client->Post(("/v1/streams/" + id).c_str(), pcm.substr(at, n), "application/octet-stream");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(r->get_header_value("X-First-Frame"), std::to_string(next));
    const float* f = reinterpret_cast<const float*>(r->body.data());
    got.insert(got.end(), f, f + r->body.size() / 4);
    next += static_cast<int64_t>(r->body.size() / 4 / dim);
    at += n;
  }
  auto fin = s.client->Post(("/v1/streams/" + id + "/finish?format=json").c_str(), "", "application/octet-stream");
  ASSERT_TRUE(fin);
  ASSERT_EQ(fin->status, 200) << fin->body;
  const json last = json::parse(fin->body);
  EXPECT_EQ(last["first"], next);
  for (const auto& row : last["frames"]) {
    const auto v = row.get<std::vector<float>>();
    got.insert(got.end(), v.begin(), v.end());
  }
  ASSERT_EQ(got.size(), want.size());
  float worst = 0;
  for (size_t i = 0; i < got.size(); ++i) worst = std::max(worst, std::fabs(got[i] - want[i]));
  EXPECT_LE(worst, 1e-6f) << "the same frames as one push in process";
  auto gone = s.client->Post(("/v1/streams/" + id).c_str(), pcm.substr(0, 320), "application/octet-stream");
  ASSERT_TRUE(gone);
  EXPECT_EQ(gone->status, 404) << "finished streams are closed";

  auto again = s.client->Post("/v1/streams", "", "application/octet-stream");
  ASSERT_TRUE(again);
  ASSERT_EQ(again->status, 201) << "the slot is free again";
  const std::string id2 = json::parse(again->body)["id"];
  auto odd = s.client->Post(("/v1/streams/" + id2).c_str(), std::string(3, '\0'), "application/octet-stream");
  ASSERT_TRUE(odd);
  EXPECT_EQ(odd->status, 400) << "an odd byte at the end of a request";
  auto del = s.client->Delete(("/v1/streams/" + id2).c_str());
  ASSERT_TRUE(del);
  EXPECT_EQ(del->status, 204);
  auto del2 = s.client->Delete(("/v1/streams/" + id2).c_str());
  ASSERT_TRUE(del2);
  EXPECT_EQ(del2->status, 404);
}

// A bounded loopback fuzz loop: 200 malformed or truncated requests (random bytes, broken
// request lines, lying Content-Length, broken chunked encoding, huge headers, early closes),
// then the server still answers correctly.
TEST(AnimationServer, SurvivesMalformedRequests) {
  serve::AnimationServerOptions o;
  o.head_timeout_s = 1;
  Server s(o);
  std::mt19937 rng(1234);
  const std::vector<std::string> prefixes = {
      "POST /v1/animate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\nRIFF",
      "POST /v1/animate HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n",
      "POST /v1/streams/00000000000000000000000000000000 HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n5\r\nab",
      "POST /v1/animate?condition=%ZZ&&&= HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -1\r\n\r\n",
      "POST /v1/animate HTTP/1.1\r\nContent-Type: multipart/form-data; boundary=\r\nContent-Length: 10\r\n\r\n--\r\n--\r\n\r\n",
      "GET /" + std::string(9000, 'a') + " HTTP/1.1\r\n\r\n",
      "GET /v1/models HTTP/1.1\r\nX: " + std::string(70000, 'b') + "\r\n\r\n",
      "\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03",  // a TLS hello
      "POST /v1/streams HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 5\r\n\r\n",
  };
  int answered = 0;
  for (int i = 0; i < 200; ++i) {
    std::string req = prefixes[rng() % prefixes.size()];
    if (rng() % 2) req = req.substr(0, rng() % (req.size() + 1));  // truncated
    const int noise = static_cast<int>(rng() % 64);
    for (int k = 0; k < noise; ++k) req.insert(req.begin() + static_cast<long>(rng() % (req.size() + 1)), static_cast<char>(rng()));
    answered += raw_request(s.port, req, 100).status != 0;
  }
  EXPECT_GT(answered, 0);
  const Reply health = test::raw_get(s.port, "/healthz");
  EXPECT_EQ(health.status, 200);
  EXPECT_EQ(health.body, "ok");
  auto r = s.client->Post("/v1/animate", shared().wav_bytes, "audio/wav");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
}

// ---------------------------------------------------------------- hostile clients (issue 32)
// The HTTP layer's own attacks (slow heads, header and chunked bombs, framing, ranges) are in
// tests/serve/hostile_test.cpp; these are the animation server's fields, types and streams.

std::string short_wav() {  // 0.75 s: quick to animate
  static const std::string bytes = [] {
    const auto& sh = shared();
    std::vector<float> clip(sh.speech.begin(), sh.speech.begin() + 12000);
    const std::string wav = test::temp_dir("serve-short") + "/short.wav";
    io::write_wav(wav, clip, 16000);
    const auto b = io::read_file(wav);
    return std::string(b.begin(), b.end());
  }();
  return bytes;
}

Reply post_raw(int port, const std::string& target, const std::string& type, const std::string& body,
               const std::string& extra = "") {
  return raw_request(port, "POST " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n" +
                               (type.empty() ? "" : "Content-Type: " + type + "\r\n") + extra +
                               "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body,
                     120000);
}

std::string multipart(const std::string& boundary, const std::string& name, const std::string& filename,
                      const std::string& content) {
  return "--" + boundary + "\r\nContent-Disposition: form-data; name=\"" + name + "\"; filename=\"" + filename +
         "\"\r\nContent-Type: audio/wav\r\n\r\n" + content + "\r\n--" + boundary + "--\r\n";
}

// Rows 1 and 7: with the access log on, text that is not UTF-8 (or that the server's own echo
// would cut mid-character) in any field is a 400 naming it; the process lives; every log line is JSON.
TEST(AnimationServer, BadTextIs400AndNeverEndsTheProcess) {
  serve::AnimationServerOptions o;
  std::mutex m;
  std::vector<std::string> lines;
  o.log = [&](const std::string& line) {
    std::lock_guard<std::mutex> lock(m);
    lines.push_back(line);
  };
  Server s(o);
  const std::string wav = short_wav();
  EXPECT_EQ(test::raw_get(s.port, "/%FF").status, 400);
  const std::string long_condition = std::string(63, 'a') + "%C3%A9";  // a 64-byte echo cuts the 'é'
  const std::vector<std::pair<std::string, std::string>> fields = {
      {"condition=%FF", "condition"},        {"condition2=%FF&style_weight=0.5", "condition2"},
      {"format=%C3", "format"},              {"mode=%FF", "mode"},
      {"style_weight=%FF", "style_weight"},  {"%FF=1", "parameter name"},
      {"condition=" + long_condition, "unknown condition"}};
  for (const auto& [query, field] : fields) {
    const Reply r = post_raw(s.port, "/v1/animate?" + query, "audio/wav", wav);
    EXPECT_EQ(r.status, 400) << query << ": " << r.body;
    EXPECT_NE(r.js().value("error", "").find(field), std::string::npos) << query << ": " << r.body;
  }
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "application/x-www-form-urlencoded", "format=%FF").status, 415);
  const Reply part = post_raw(s.port, "/v1/animate", "multipart/form-data; boundary=zz", multipart("zz", "\xff", "a.wav", wav));
  EXPECT_EQ(part.status, 400) << part.body;
  EXPECT_NE(part.body.find("part name"), std::string::npos) << part.body;
  const Reply file = post_raw(s.port, "/v1/animate", "multipart/form-data; boundary=zz", multipart("zz", "audio", "\xc3.wav", wav));
  EXPECT_EQ(file.status, 400) << file.body;
  EXPECT_NE(file.body.find("filename"), std::string::npos) << file.body;
  EXPECT_EQ(test::raw_get(s.port, "/healthz").status, 200);
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "audio/wav", wav).status, 200) << "a valid request still works";
  s.server->stop();
  std::lock_guard<std::mutex> lock(m);
  EXPECT_GE(lines.size(), fields.size() + 5);
  for (const std::string& line : lines) {
    EXPECT_FALSE(json::parse(line, nullptr, false).is_discarded()) << line;
    for (char c : line) EXPECT_GE(static_cast<unsigned char>(c), 0x20u) << line;
  }
}

// Row 8: media types compared case-insensitively before any body parsing; audio is accepted,
// anything else is a 415 that says what to send, never a 413 under the limit or a 5xx.
TEST(AnimationServer, MediaTypesDecideHowTheBodyIsRead) {
  Server s;
  const std::string wav = short_wav();
  const Reply plain = post_raw(s.port, "/v1/animate", "audio/wav", wav);
  ASSERT_EQ(plain.status, 200) << plain.body;
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "", wav).body, plain.body) << "no type: the body is the audio";
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "Audio/WAV", wav).body, plain.body);
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "MULTIPART/FORM-DATA; BOUNDARY=zz", multipart("zz", "audio", "a.wav", wav)).body,
            plain.body);
  for (const char* type : {"TEXT/PLAIN", "Application/JSON", "application/x-www-form-urlencoded"}) {
    const Reply r = post_raw(s.port, "/v1/animate", type, wav);
    EXPECT_EQ(r.status, 415) << type;
    EXPECT_NE(r.body.find("Content-Type: application/octet-stream"), std::string::npos) << r.body;
  }
  std::string big(64 * 1024, '\0');
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "application/x-www-form-urlencoded", big).status, 415) << "not 413";
  std::mt19937 rng(7);
  std::string junk(5000, '\0');
  for (char& c : junk) c = static_cast<char>(rng());
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "application/x-www-form-urlencoded", junk).status, 415) << "not 500";
}

// Row 2: stream ids are 128 bits from the OS (secret.h); row 10: no cross-origin or rebound
// request opens or feeds one.
TEST(AnimationServer, StreamIdsAreSecretAndCrossOriginChangesAreRefused) {
  serve::AnimationServerOptions o;
  o.max_streams = 4;
  Server s(o);
  const std::string self = "Host: 127.0.0.1:" + std::to_string(s.port) + "\r\n";
  auto open = [&](const std::string& head) {
    return raw_request(s.port, "POST /v1/streams HTTP/1.1\r\n" + head + "Content-Type: text/plain\r\n"
                                   "Content-Length: 0\r\nConnection: close\r\n\r\n");
  };
  EXPECT_EQ(open(self + "Origin: http://evil.example\r\n").status, 403);
  EXPECT_EQ(open("Host: attacker.example:" + std::to_string(s.port) + "\r\n").status, 403);
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "multipart/form-data; boundary=zz", multipart("zz", "audio", "a.wav", short_wav()),
                     "Origin: http://evil.example\r\n").status,
            403);
  std::set<std::string> ids;
  for (int i = 0; i < 20; ++i) {
    const Reply r = open(self + "Origin: http://127.0.0.1:" + std::to_string(s.port) + "\r\n");
    ASSERT_EQ(r.status, 201) << r.body;
    const std::string id = r.js()["id"];
    EXPECT_EQ(id.size(), 32u);
    EXPECT_EQ(id.find_first_not_of("0123456789abcdef"), std::string::npos);
    ids.insert(id);
    EXPECT_EQ(raw_request(s.port, "DELETE /v1/streams/" + id + " HTTP/1.1\r\n" + self + "Connection: close\r\n\r\n").status,
              204);
  }
  EXPECT_EQ(ids.size(), 20u);
}

// Rows 5 and 11: a push's body is bounded by the stream's max_seconds however it is framed, and
// checked whole before any of it is fed; idle streams are dropped on a timer.
TEST(AnimationServer, StreamPushesAreBoundedCheckedFirstAndIdleStreamsExpire) {
  serve::AnimationServerOptions o;
  o.max_seconds = 1;
  o.stream_idle_s = 0.3;
  Server s(o);
  const auto& sh = shared();
  auto open = [&] {
    auto r = s.client->Post("/v1/streams", "", "application/octet-stream");
    return r && r->status == 201 ? json::parse(r->body)["id"].get<std::string>() : std::string();
  };
  const std::string id = open();
  ASSERT_FALSE(id.empty());
  // An endless chunked push: 413 once the stream's 1 s (32,000 bytes) is passed, without reading on.
  const int fd = test::raw_connect(s.port);
  ASSERT_GE(fd, 0);
  test::raw_send(fd, "POST /v1/streams/" + id + " HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n");
  const std::string chunk = "1000\r\n" + std::string(4096, '\0') + "\r\n";
  size_t sent = 0;
  char reply[16] = {};
  for (;;) {
    if (sent > (64u << 20)) break;
    if (!test::raw_send(fd, chunk)) break;
    sent += chunk.size();
    if (::recv(fd, reply, sizeof reply - 1, MSG_DONTWAIT) > 0) break;
  }
  ::close(fd);
  EXPECT_LT(sent, 8u << 20) << "answered long before 64 MB";
  EXPECT_EQ(std::string(reply).substr(0, 12), "HTTP/1.1 413");
  // A 3-byte push is refused before any of it is fed: the whole clip afterwards gives exactly
  // the frames of an in-process stream.
  auto odd = s.client->Post(("/v1/streams/" + id).c_str(), std::string(3, '\0'), "application/octet-stream");
  ASSERT_TRUE(odd);
  EXPECT_EQ(odd->status, 400);
  std::string pcm(16000 * 2, '\0');
  for (size_t i = 0; i < 16000; ++i) {
    const int16_t v = static_cast<int16_t>(std::lround(std::clamp(sh.speech[i], -1.0f, 32767 / 32768.0f) * 32768));
    std::memcpy(&pcm[2 * i], &v, 2);
  }
  auto fed = s.client->Post(("/v1/streams/" + id).c_str(), pcm, "application/octet-stream");
  ASSERT_TRUE(fed);
  ASSERT_EQ(fed->status, 200) << fed->body;
  Stream local = sh.model.stream(sh.face.vertices.data(), sh.face.vertices.size(), {sh.model.conditions().front()});
  const std::vector<float> want = local.push(sh.speech.data(), 16000);
  EXPECT_EQ(fed->body.size(), want.size() * sizeof(float)) << "no sample of the refused pushes was fed";
  // Idle for more than 0.3 s: dropped without another stream being opened.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  int open_streams = -1;
  while (std::chrono::steady_clock::now() < deadline && open_streams != 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    open_streams = json::parse(s.client->Get("/v1/status")->body)["streams"];
  }
  EXPECT_EQ(open_streams, 0);
  auto gone = s.client->Post(("/v1/streams/" + id).c_str(), pcm.substr(0, 320), "application/octet-stream");
  ASSERT_TRUE(gone);
  EXPECT_EQ(gone->status, 404);
}

// Row 6: the decoder stops at max_seconds (a long or lying file costs no more), inside the worker limit.
TEST(AnimationServer, LongAudioIsRefusedWithoutDecodingIt) {
  const std::string flac = test::temp_dir("serve-flac") + "/silence.flac";
  io::write_wav(flac, std::vector<float>(300 * 16000, 0.0f), 16000);  // 300 s of silence, a small file
  EXPECT_THROW(io::read_audio(flac, 1.0), io::AudioTooLong) << "the 1 s limit refuses it (from its header)";
  serve::AnimationServerOptions o;
  o.max_seconds = 1;
  Server s(o);
  const auto b = io::read_file(flac);
  const Reply r = post_raw(s.port, "/v1/animate", "audio/flac", std::string(b.begin(), b.end()));
  EXPECT_EQ(r.status, 413) << r.body;
  EXPECT_NE(r.body.find("limit of 1"), std::string::npos) << r.body;
  EXPECT_EQ(post_raw(s.port, "/v1/animate", "audio/wav", short_wav()).status, 200);
}

// Issue 31 item 10: what the viewer's first screen needs: the face at rest and a sample sentence.
TEST(AnimationServer, FirstScreenHasTheFaceAndASample) {
  serve::AnimationServerOptions o;
  o.model_name = "the demo model";
  Server s(o);
  auto models = s.client->Get("/v1/models");
  ASSERT_TRUE(models);
  EXPECT_EQ(json::parse(models->body)["model"], "the demo model");
  auto glb = s.client->Get("/v1/face.glb");
  ASSERT_TRUE(glb);
  ASSERT_EQ(glb->status, 200);
  EXPECT_EQ(glb->body.substr(0, 4), "glTF");
  auto wav = s.client->Get("/v1/sample.wav");
  ASSERT_TRUE(wav);
  ASSERT_EQ(wav->status, 200);
  EXPECT_EQ(wav->body.substr(0, 4), "RIFF");
  auto animated = s.client->Post("/v1/animate", wav->body, "audio/wav");
  ASSERT_TRUE(animated);
  EXPECT_EQ(animated->status, 200) << animated->body;
}

}  // namespace
