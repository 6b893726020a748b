#include "study_fixture.h"

#include <filesystem>
#include <fstream>

namespace codetalker::test {

serve::Study make_fake_study(const std::string& dir, int pairs, int max_plays) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(dir) / "videos");
  serve::Study s;
  s.title = "Fixture study";
  s.instructions = "Turn on the sound.";
  s.questions = serve::default_questions();
  s.max_plays = max_plays;
  for (int i = 0; i < pairs; ++i) {
    char id[16];
    std::snprintf(id, sizeof id, "p%02d", i);
    serve::StudyPair p{id, {"Alpha", std::string("videos/") + id + "_a.mp4"},
                       {"Beta", std::string("videos/") + id + "_b.mp4"}};
    for (const auto* v : {&p.a, &p.b}) {
      std::ofstream f(fs::path(dir) / v->video, std::ios::binary);
      f << "video " << id << " " << v->method;
    }
    s.pairs.push_back(p);
  }
  serve::write_study((fs::path(dir) / "study.yaml").string(), s);
  return serve::load_study((fs::path(dir) / "study.yaml").string());
}

}  // namespace codetalker::test

#include <cmath>

#include "codetalker/io/array.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "test_support.h"

namespace codetalker::test {

std::string bundled_face() { return source_dir() + "/models/synth_face.ply"; }

void make_prediction_dirs(const std::string& dir, int clips, int frames) {
  namespace fs = std::filesystem;
  const io::Mesh face = io::read_mesh(bundled_face());
  const int64_t V = face.num_vertices();
  float ymin = 1e9f, ymax = -1e9f;
  for (int64_t v = 0; v < V; ++v) {
    ymin = std::min(ymin, face.vertices[size_t(v * 3 + 1)]);
    ymax = std::max(ymax, face.vertices[size_t(v * 3 + 1)]);
  }
  for (const char* sub : {"A", "B", "wav"}) fs::create_directories(fs::path(dir) / sub);
  for (int c = 0; c < clips; ++c) {
    const std::string name = "clip" + std::to_string(c);
    for (int m = 0; m < 2; ++m) {
      std::vector<float> anim(size_t(frames) * size_t(V) * 3);
      for (int t = 0; t < frames; ++t) {
        const float open = (m == 0 ? 0.15f : 0.05f) * std::sin(float(t) * 0.6f + float(c)) * (ymax - ymin);
        for (int64_t v = 0; v < V; ++v) {
          const float* p = &face.vertices[size_t(v * 3)];
          float* q = &anim[(size_t(t) * size_t(V) + size_t(v)) * 3];
          const float below = std::max(0.0f, (ymin + 0.45f * (ymax - ymin)) - p[1]);  // lower face moves down
          q[0] = p[0];
          q[1] = p[1] - open * below / (ymax - ymin);
          q[2] = p[2];
        }
      }
      io::write_npy((fs::path(dir) / (m == 0 ? "A" : "B") / (name + ".npy")).string(),
                    io::Array::from_floats(anim, {frames, V * 3}));
    }
    std::vector<float> tone(size_t(frames) * 16000 / 30);
    for (size_t i = 0; i < tone.size(); ++i) tone[i] = 0.2f * std::sin(float(i) * 2 * 3.14159265f * (220.0f + 40.0f * float(c)) / 16000.0f);
    io::write_wav((fs::path(dir) / "wav" / (name + ".wav")).string(), tone, 16000);
  }
}

}  // namespace codetalker::test
