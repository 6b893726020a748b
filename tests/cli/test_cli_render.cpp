// End-to-end checks of `codetalker render` on the bundled synthetic face.
#include <gtest/gtest.h>

#include <filesystem>

#include "codetalker/io/array.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

namespace {

std::string cli() { return ::codetalker::test::cli_path(); }
std::string face() { return test::source_dir() + "/models/synth_face.ply"; }

// `frames` copies of the face, the lower half pushed down by `open` on odd frames.
std::string write_animation(const std::string& dir, int frames, float open) {
  io::Mesh m = io::read_mesh(face());
  std::vector<float> v;
  for (int t = 0; t < frames; ++t)
    for (size_t i = 0; i < m.vertices.size(); i += 3) {
      const float drop = t % 2 == 1 && m.vertices[i + 1] < 0 ? open : 0.0f;
      v.insert(v.end(), {m.vertices[i], m.vertices[i + 1] - drop, m.vertices[i + 2]});
    }
  const std::string path = dir + "/anim.npy";
  io::write_npy(path, io::Array::from_floats(v, {frames, static_cast<int64_t>(m.vertices.size())}));
  return path;
}

}  // namespace

TEST(CliRender, AntiAliasingModesRotationAndFrames) {
  const std::string d = test::temp_dir("cli_render");
  const std::string anim = write_animation(d, 4, 0.01f);
  const std::string base = cli() + " render -q --vertices " + anim + " --mesh " + face() + " --dataset vocaset --size 160";
  std::string out;
  for (const char* aa : {"fxaa", "msaa", "none"}) {
    const std::string video = d + "/" + aa + ".mp4";
    ASSERT_EQ(test::run_command(base + " --aa " + aa + " --out " + video, &out), 0) << out;
    EXPECT_GT(fs::file_size(video), 1000u) << aa;
  }
  ASSERT_EQ(test::run_command(base + " --rotation 0,30,0 --frames-dir " + d + "/frames", &out), 0) << out;
  EXPECT_TRUE(fs::exists(d + "/frames/frame_000003.png"));
  EXPECT_FALSE(fs::exists(d + "/frames/frame_000004.png"));
}

TEST(CliRender, BadInputNamesTheProblemAndWritesNothing) {
  const std::string d = test::temp_dir("cli_render_bad");
  const std::string anim = write_animation(d, 2, 0.0f);
  const std::string base = cli() + " render -q --mesh " + face() + " --dataset vocaset --size 64";
  std::string out;
  EXPECT_NE(test::run_command(base + " --vertices " + anim + " --aa blur --out " + d + "/a.mp4", &out), 0);
  EXPECT_NE(out.find("--aa"), std::string::npos) << out;
  EXPECT_NE(test::run_command(base + " --vertices " + anim + " --rotation 10,20 --out " + d + "/b.mp4", &out), 0);
  EXPECT_NE(out.find("three angles"), std::string::npos) << out;
  EXPECT_NE(test::run_command(base + " --vertices " + anim + " --rotation 10,x,0 --out " + d + "/c.mp4", &out), 0);
  EXPECT_NE(out.find("'x' is not a number"), std::string::npos) << out;
  // An animation of another mesh: the vertex counts are named.
  io::write_npy(d + "/other.npy", io::Array::from_floats(std::vector<float>(2 * 30, 0.f), {2, 30}));
  EXPECT_NE(test::run_command(base + " --vertices " + d + "/other.npy --out " + d + "/d.mp4", &out), 0);
  EXPECT_NE(out.find("other.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("10-vertex"), std::string::npos) << out;
  for (const char* f : {"a.mp4", "b.mp4", "c.mp4", "d.mp4"}) EXPECT_FALSE(fs::exists(d + "/" + f)) << f;
}
