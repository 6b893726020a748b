// study make: renders both methods' clips with audio and writes study.yaml.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "codetalker/io/error.h"
#include "codetalker/serve/study.h"
#include "study_fixture.h"
#include "test_support.h"

namespace {

using namespace codetalker;
namespace fs = std::filesystem;

std::string head(const std::string& path, size_t n) {
  std::ifstream f(path, std::ios::binary);
  std::string s(n, '\0');
  f.read(&s[0], static_cast<std::streamsize>(n));
  s.resize(static_cast<size_t>(f.gcount()));
  return s;
}

TEST(StudyMake, RendersPairsWithAudioAndWritesStudyYaml) {
  const std::string dir = test::temp_dir("study_make");
  test::make_prediction_dirs(dir, 2, 12);
  fs::create_directories(dir + "/B_only");
  serve::MakeStudyOptions o;
  o.a_dir = dir + "/A";
  o.b_dir = dir + "/B";
  o.name_a = "CodeTalker";
  o.name_b = "FaceFormer";
  o.mesh = test::bundled_face();
  o.wav_dir = dir + "/wav";
  o.dataset = "vocaset";
  o.size = 64;
  o.out = dir + "/study";
  o.quiet = true;
  const serve::Study s = serve::make_study(o);
  ASSERT_EQ(s.pairs.size(), 2u);
  const serve::Study back = serve::load_study(dir + "/study/study.yaml");
  ASSERT_EQ(back.pairs.size(), 2u);
  EXPECT_EQ(back.pairs[0].id, "clip0");
  EXPECT_EQ(back.pairs[0].a.method, "CodeTalker");
  EXPECT_EQ(back.pairs[0].b.method, "FaceFormer");
  EXPECT_EQ(back.pairs[1].b.video, "videos/clip1_b.mp4");
  EXPECT_EQ(back.questions, serve::default_questions());
  EXPECT_EQ(back.max_plays, 3);
  EXPECT_EQ(back.fingerprint(), s.fingerprint());
  for (const auto& p : back.pairs)
    for (const auto* v : {&p.a, &p.b}) {
      const std::string path = back.video_path(*v);
      EXPECT_GT(fs::file_size(path), 500u) << path;
      EXPECT_EQ(head(path, 8).substr(4), "ftyp") << path;  // an MP4
    }
  // The two methods' videos differ (different motion).
  EXPECT_NE(head(back.video_path(back.pairs[0].a), 1 << 20), head(back.video_path(back.pairs[0].b), 1 << 20));

  // --clips 1 keeps the first clip.
  o.clips = 1;
  o.out = dir + "/study1";
  EXPECT_EQ(serve::make_study(o).pairs.size(), 1u);

  // Missing speech: an error naming the file, no study.yaml.
  fs::remove(dir + "/wav/clip1.wav");
  o.clips = 0;
  o.out = dir + "/study2";
  try {
    serve::make_study(o);
    ADD_FAILURE() << "accepted a clip without speech";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("clip1.wav"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir + "/study2/study.yaml"));
  // No common clip.
  o.b_dir = dir + "/B_only";
  EXPECT_THROW(serve::make_study(o), FormatError);
}

}  // namespace
