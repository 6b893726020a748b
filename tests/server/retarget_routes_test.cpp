// The landmark picker's endpoints (src/serve/animation/retarget_routes.h) on their own HTTP
// server over loopback, with limits small enough to reach: a mesh over max_vertices is a 413
// naming both counts, a fit past fit_timeout_s is a 503 saying so while it goes on alone, and a
// fit asked for meanwhile is a 503 (one at a time). No model: the sample animation is the
// template standing still. The template comes with its default landmarks. (The page itself and the fits that succeed: tests/browser/retarget_e2e.mjs.)
#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <string>

#include "animation/retarget_routes.h"
#include "codetalker/codetalker.h"
#include "codetalker/io/file.h"
#include "http_util.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using nlohmann::json;

std::string file_text(const std::string& path) {
  const auto b = io::read_file(path);
  return std::string(b.begin(), b.end());
}

// A flat grid of n × n vertices as OBJ text.
std::string grid_obj(int n) {
  std::string s;
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) s += "v " + std::to_string(x) + " " + std::to_string(y) + " 0\n";
  for (int y = 0; y + 1 < n; ++y)
    for (int x = 0; x + 1 < n; ++x) {
      const int a = y * n + x + 1;
      s += "f " + std::to_string(a) + " " + std::to_string(a + 1) + " " + std::to_string(a + n) + "\n";
    }
  return s;
}

std::string error_of(const httplib::Result& r) {
  const json j = json::parse(r->body, nullptr, false);
  return j.is_object() && j.contains("error") ? j["error"].get<std::string>() : "";
}

TEST(RetargetRoutes, LimitsOnVerticesTimeAndOneFitAtATime) {
  const Face face = load_face(test::source_dir() + "/models/synth_face.ply");
  serve::RetargetContext c;
  c.face = &face;
  c.admitted = [](const std::function<void()>& work) { work(); };
  c.sample_animation = [&face] { return Animation{1, static_cast<int64_t>(face.vertices.size()), 30, face.vertices}; };
  c.landmarks = {{"nose_tip", 2073}, {"chin", 1116}};
  c.max_vertices = 5000;
  c.fit_timeout_s = 0.2;  // the template's fit onto itself takes seconds
  serve::HttpServer http("test");
  serve::HttpLimits limits;
  limits.max_body = c.max_body;
  http.set_limits(limits);
  serve::RetargetRoutes routes(c);
  routes.add_to(http);
  http.bind("127.0.0.1", 0);
  const int port = http.start();
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(60, 0);

  const auto info = client.Get("/v1/retarget");
  ASSERT_TRUE(info);
  EXPECT_EQ(info->status, 200);
  EXPECT_EQ(json::parse(info->body)["limits"]["max_vertices"], 5000);
  // The template as the fit reads it, with its default landmarks for the page's rows.
  const auto source = client.Get("/v1/retarget/source");
  ASSERT_TRUE(source);
  const json sj = json::parse(source->body);
  EXPECT_EQ(sj["vertices"], face.vertices.size() / 3);
  EXPECT_EQ(sj["positions"].get<std::vector<float>>(), face.vertices);
  EXPECT_EQ(sj["faces"].get<std::vector<int32_t>>(), face.faces);
  EXPECT_EQ(sj["landmarks"], json::parse(R"([{"name": "nose_tip", "source": 2073}, {"name": "chin", "source": 1116}])"));

  // 80 × 80 = 6,400 vertices: over the limit, and the answer names both counts.
  const auto big = client.Post("/v1/retarget/mesh", httplib::MultipartFormDataItems{{"mesh", grid_obj(80), "grid.obj", ""}});
  ASSERT_TRUE(big);
  EXPECT_EQ(big->status, 413);
  EXPECT_NE(error_of(big).find("6400 vertices"), std::string::npos) << error_of(big);
  EXPECT_NE(error_of(big).find("5000"), std::string::npos) << error_of(big);
  const auto small = client.Post("/v1/retarget/mesh", httplib::MultipartFormDataItems{{"mesh", grid_obj(20), "grid.obj", ""}});
  ASSERT_TRUE(small);
  EXPECT_EQ(small->status, 200);
  EXPECT_EQ(json::parse(small->body)["vertices"], 400);
  EXPECT_EQ(json::parse(small->body)["name"], "grid.obj");

  const std::string head = file_text(test::source_dir() + "/models/synth_face.ply");
  const auto slow = client.Post("/v1/retarget/fit", httplib::MultipartFormDataItems{{"target", head, "head.ply", ""}});
  ASSERT_TRUE(slow);
  EXPECT_EQ(slow->status, 503);
  EXPECT_NE(error_of(slow).find("longer than the server's limit"), std::string::npos) << error_of(slow);
  // It runs on: another fit is refused, and the state says so.
  const auto second = client.Post("/v1/retarget/fit", httplib::MultipartFormDataItems{{"target", head, "head.ply", ""}});
  ASSERT_TRUE(second);
  EXPECT_EQ(second->status, 503);
  EXPECT_NE(error_of(second).find("one at a time"), std::string::npos) << error_of(second);
  EXPECT_TRUE(json::parse(client.Get("/v1/retarget")->body)["fitting"].get<bool>());
  http.stop();
}  // ~RetargetRoutes waits for the fit

}  // namespace
