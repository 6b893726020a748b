// `codetalker serve` with a rig over loopback: format=arkit answers the rig's weights (JSON as
// `rig solve` writes them, csv=1 the Live Link CSV) equal to `predict --rig` for the same clip;
// streams give the weights per frame, equal to the whole clip's; the errors of format=arkit.
#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/file.h"
#include "codetalker/rig/weights_file.h"
#include "codetalker/serve/animation_server.h"
#include "bundled_model.h"
#include "test_support.h"

namespace {

using namespace codetalker;
using nlohmann::json;
namespace fs = std::filesystem;
const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

using test::bundled;

// The bundled model, its face, a spoken sentence and the facecap rig fitted to the face (once).
struct Shared {
  Animator model{test::bundled_options()};
  Face face = load_face(bundled("models/synth_face.ply"));
  std::string dir = test::temp_dir("serve-character"), wav = dir + "/speech.wav", rig = dir + "/facecap.glb";
  std::vector<float> speech;
  std::string wav_bytes;
  std::shared_ptr<const character::Character> character;
  explicit Shared(const std::string& facecap) {
    data::synth::Voice v;
    v.name = "en+m3";
    io::write_wav(wav, data::synth::synthesize("Speech driven facial animation.", v).samples, 16000);
    const auto b = io::read_file(wav);
    wav_bytes.assign(b.begin(), b.end());
    speech = load_audio(wav);
    fs::copy_file(facecap, rig, fs::copy_options::overwrite_existing);
    character::CharacterOptions o;
    o.rig = rig;
    character = std::make_shared<const character::Character>(io::Mesh{face.vertices, face.faces},
                                                             bundled("models/synth_face.ply"), o);
  }
};

class CharacterServer : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string facecap = test::shared_path(kFacecap);
    if (facecap.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
    static Shared s(facecap);
    sh_ = &s;
  }
  void start(bool with_rig) {
    serve::AnimationServerOptions o;
    o.port = 0;
    if (with_rig) o.character = sh_->character;
    server_ = std::make_unique<serve::AnimationServer>(sh_->model, sh_->face, o);
    client_ = std::make_unique<httplib::Client>("127.0.0.1", server_->start());
    client_->set_read_timeout(120, 0);
  }
  rig::Solution expected() const {
    const Animation a = sh_->model.animate(sh_->speech, sh_->face.vertices, {sh_->model.conditions().front()});
    return sh_->character->weights(a.vertices.data(), a.frames, a.vertex_dim);
  }
  Shared* sh_ = nullptr;
  std::unique_ptr<serve::AnimationServer> server_;
  std::unique_ptr<httplib::Client> client_;
};

std::string error_of(const httplib::Result& r) {
  return r ? json::parse(r->body, nullptr, false).value("error", std::string("(no error field)")) : "(no reply)";
}

TEST_F(CharacterServer, ArkitWeightsEqualPredictRigAndTheLiveLinkCsv) {
  start(true);
  auto models = client_->Get("/v1/models");
  ASSERT_TRUE(models);
  const json m = json::parse(models->body);
  EXPECT_NE(m["formats"].dump().find("arkit"), std::string::npos) << m.dump();
  EXPECT_EQ(m["rig"]["mesh"], "head");
  EXPECT_EQ(m["rig"]["names"].size(), 52u);

  auto r = client_->Post("/v1/animate?format=arkit", sh_->wav_bytes, "audio/wav");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  const rig::Solution want = expected();
  // The JSON `rig solve` writes for this clip (but the solve's time in its report).
  json j = json::parse(r->body), expect = json::parse(rig::weights_json(want, sh_->model.fps()));
  ASSERT_TRUE(j.contains("report"));
  j["report"].erase("seconds"), expect["report"].erase("seconds");
  EXPECT_TRUE(j == expect) << "the server's weights are not the library's for this clip";
  EXPECT_EQ(j["names"].size(), 52u);
  EXPECT_EQ(j["arkit"]["jawOpen"], "jawOpen");
  ASSERT_EQ(j["weights"].size(), static_cast<size_t>(want.num_frames));

  auto csv = client_->Post("/v1/animate?format=arkit&csv=1", sh_->wav_bytes, "audio/wav");
  ASSERT_TRUE(csv);
  ASSERT_EQ(csv->status, 200) << csv->body;
  EXPECT_EQ(csv->body, rig::live_link_csv(want, sh_->model.fps()));
  EXPECT_EQ(csv->body.rfind("Timecode,BlendShapeCount,EyeBlinkLeft,", 0), 0u) << csv->body.substr(0, 80);

  // `codetalker predict --rig` on the same clip writes the same weights.
  if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
  const std::string out = sh_->dir + "/predict.json";
  std::string log;
  ASSERT_EQ(test::run_command("'" + test::cli_path() + "' -q predict --config " + bundled("config/synth/stage2.yaml") +
                                  " --checkpoint " + bundled("models/synth_stage2.pth.tar") + " --vqvae " +
                                  bundled("models/synth_stage1.pth.tar") + " --wav2vec2 " + bundled("config/synth/wav2vec2") +
                                  " --template " + bundled("models/synth_face.ply") + " --wav " + sh_->wav +
                                  " --condition " + sh_->model.conditions().front() + " --rig " + sh_->rig + " --out " + out,
                              &log),
            0)
      << log;
  const auto bytes = io::read_file(out);
  const json p = json::parse(bytes.begin(), bytes.end());
  EXPECT_EQ(p["weights"], j["weights"]);
  EXPECT_EQ(p["names"], j["names"]);
}

TEST_F(CharacterServer, StreamsGiveTheWeightsPerFrame) {
  start(true);
  const std::string cond = sh_->model.conditions().front();
  auto open = client_->Post(("/v1/streams?condition=" + cond).c_str(), "", "application/octet-stream");
  ASSERT_TRUE(open);
  ASSERT_EQ(open->status, 201) << open->body;
  const std::string id = json::parse(open->body)["id"];
  std::string pcm(sh_->speech.size() * 2, '\0');
  for (size_t i = 0; i < sh_->speech.size(); ++i) {
    const int16_t v = static_cast<int16_t>(std::lround(std::clamp(sh_->speech[i], -1.0f, 32767 / 32768.0f) * 32768));
    std::memcpy(&pcm[2 * i], &v, 2);
  }
  // Pushes asking for vertices and for weights, in turn: every frame is solved either way.
  std::vector<std::vector<float>> weights;  // per frame emitted (empty: sent as vertices)
  const int64_t dim = sh_->model.vertex_dim();
  size_t at = 0;
  for (int k = 0; at < pcm.size(); ++k) {
    const size_t n = std::min<size_t>(2 * 4000, pcm.size() - at);
    const bool arkit = k % 2 == 1;
    auto r = client_->Post(("/v1/streams/" + id + (arkit ? "?format=arkit" : "?format=json")).c_str(), pcm.substr(at, n),
                           "application/octet-stream");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json j = json::parse(r->body);
    ASSERT_EQ(j["first"].get<int64_t>(), static_cast<int64_t>(weights.size()));
    if (arkit) {
      EXPECT_EQ(j["names"].size(), 52u);
      for (const auto& w : j["weights"]) weights.push_back(w.get<std::vector<float>>());
    } else {
      weights.resize(weights.size() + j["frames"].size());
    }
    at += n;
  }
  auto fin = client_->Post(("/v1/streams/" + id + "/finish?format=arkit").c_str(), "", "application/octet-stream");
  ASSERT_TRUE(fin);
  ASSERT_EQ(fin->status, 200) << fin->body;
  const json last = json::parse(fin->body);
  EXPECT_EQ(last["first"].get<int64_t>(), static_cast<int64_t>(weights.size()));
  for (const auto& w : last["weights"]) weights.push_back(w.get<std::vector<float>>());

  // In process: the same stream's frames, solved as one clip.
  Stream local = sh_->model.stream(sh_->face.vertices.data(), sh_->face.vertices.size(), {cond});
  std::vector<float> all = local.push(sh_->speech.data(), sh_->speech.size());
  const std::vector<float> rest = local.finish();
  all.insert(all.end(), rest.begin(), rest.end());
  const int64_t T = static_cast<int64_t>(all.size()) / dim;
  ASSERT_EQ(static_cast<int64_t>(weights.size()), T) << "the finish emitted " << last["weights"].size();
  const rig::Solution whole = sh_->character->weights(all.data(), T, dim);
  float worst = 0;
  int64_t compared = 0;
  for (int64_t t = 0; t < T; ++t) {
    if (weights[static_cast<size_t>(t)].empty()) continue;  // sent as vertices
    ASSERT_EQ(weights[static_cast<size_t>(t)].size(), whole.names.size());
    for (size_t k = 0; k < whole.names.size(); ++k)
      worst = std::max(worst, std::fabs(weights[static_cast<size_t>(t)][k] - whole.frame(t)[k]));
    ++compared;
  }
  EXPECT_GT(compared, T / 3);
  EXPECT_LE(worst, 1e-5f) << "streamed weights are the whole clip's solve";
}

TEST_F(CharacterServer, ArkitErrors) {
  start(false);
  auto none = client_->Post("/v1/animate?format=arkit", sh_->wav_bytes, "audio/wav");
  ASSERT_TRUE(none);
  EXPECT_EQ(none->status, 400);
  EXPECT_NE(error_of(none).find("--rig"), std::string::npos) << error_of(none);
  auto stream = client_->Post("/v1/streams", "", "application/octet-stream");
  ASSERT_TRUE(stream);
  const std::string id = json::parse(stream->body)["id"];
  auto push = client_->Post(("/v1/streams/" + id + "?format=arkit").c_str(), std::string(640, '\0'), "application/octet-stream");
  ASSERT_TRUE(push);
  EXPECT_EQ(push->status, 400) << push->body;
  server_.reset();
  start(true);
  auto csv_json = client_->Post("/v1/animate?format=json&csv=1", sh_->wav_bytes, "audio/wav");
  ASSERT_TRUE(csv_json);
  EXPECT_EQ(csv_json->status, 400) << "csv is for format=arkit";
  httplib::MultipartFormDataItems items = {{"audio", sh_->wav_bytes, "speech.wav", "audio/wav"},
                                           {"template", std::string(64, '\0'), "face.npy", "application/octet-stream"}};
  auto with_template = client_->Post("/v1/animate?format=arkit", items);
  ASSERT_TRUE(with_template);
  EXPECT_EQ(with_template->status, 400);
  EXPECT_NE(error_of(with_template).find("template"), std::string::npos) << error_of(with_template);
}

}  // namespace
