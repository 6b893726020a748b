// character::Character: the fit cached beside the mesh (reused, recomputed when stale), a FIT
// given instead of a mesh, the rig's weights for whole clips and streamed frames, bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "test_support.h"

namespace codetalker {
namespace {

namespace fs = std::filesystem;
const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

io::Mesh bundled_face() { return io::read_mesh(test::source_dir() + "/models/synth_face.ply"); }

// `m` scaled and moved: the same head in other units and place (its identity another).
io::Mesh moved(io::Mesh m, float scale, float dx) {
  for (size_t i = 0; i < m.vertices.size(); ++i) m.vertices[i] = m.vertices[i] * scale + (i % 3 == 0 ? dx : 0.f);
  return m;
}

// T frames of the face: the lower half opening and closing (a jaw), template included.
std::vector<float> jaw_frames(const io::Mesh& face, int64_t T) {
  float ymin = face.vertices[1], ymax = ymin;
  for (int64_t v = 0; v < face.num_vertices(); ++v)
    ymin = std::min(ymin, face.vertices[3 * v + 1]), ymax = std::max(ymax, face.vertices[3 * v + 1]);
  const float mid = 0.5f * (ymin + ymax), size = ymax - ymin;
  std::vector<float> frames;
  for (int64_t t = 0; t < T; ++t) {
    const float open = 0.05f * size * static_cast<float>(0.5 - 0.5 * std::cos(6.283185307 * double(t) / double(T)));
    for (int64_t v = 0; v < face.num_vertices(); ++v) {
      const float y = face.vertices[3 * v + 1];
      const float drop = y < mid ? open * (mid - y) / (mid - ymin) : 0.f;
      frames.insert(frames.end(), {face.vertices[3 * v], y - drop, face.vertices[3 * v + 2]});
    }
  }
  return frames;
}

TEST(Character, CachesTheFitBesideTheMeshAndRecomputesAStaleOne) {
  const std::string dir = test::temp_dir("character_cache");
  const io::Mesh face = bundled_face();
  const std::string target = dir + "/head.ply";
  io::write_ply(target, moved(face, 100.f, 40.f));
  character::CharacterOptions o;
  o.target = target;
  const std::string cache = character::fit_cache_path(target, "", retarget::identity_of(face));
  EXPECT_EQ(fs::path(cache).parent_path(), fs::path(dir));
  ASSERT_FALSE(fs::exists(cache));

  const character::Character first(face, "synth_face.ply", o);
  EXPECT_TRUE(first.fit_origin().computed);
  EXPECT_EQ(first.fit_origin().path, cache);
  ASSERT_TRUE(fs::exists(cache));
  const auto written = fs::last_write_time(cache);

  const character::Character second(face, "synth_face.ply", o);  // from the cache
  EXPECT_FALSE(second.fit_origin().computed) << second.fit_origin().reason;
  EXPECT_EQ(fs::last_write_time(cache), written);
  const std::vector<float> frames = jaw_frames(face, 6);
  EXPECT_EQ(first.vertices(frames.data(), 6, 3 * face.num_vertices()),
            second.vertices(frames.data(), 6, 3 * face.num_vertices()));

  // The mesh changed (another size): its identity is not the cache's, so the fit is redone.
  io::write_ply(target, moved(face, 90.f, 40.f));
  const character::Character third(face, "synth_face.ply", o);
  EXPECT_TRUE(third.fit_origin().computed);
  EXPECT_NE(third.fit_origin().reason.find("another version"), std::string::npos) << third.fit_origin().reason;
  EXPECT_EQ(retarget::read_fit(cache).target, retarget::identity_of(io::read_mesh(target)));

  // The FIT itself as the target: the same motion.
  character::CharacterOptions by_fit;
  by_fit.target = cache;
  ASSERT_TRUE(character::is_fit_file(cache));
  EXPECT_FALSE(character::is_fit_file(target));
  const character::Character from_fit(face, "synth_face.ply", by_fit);
  EXPECT_EQ(from_fit.vertices(frames.data(), 6, 3 * face.num_vertices()),
            third.vertices(frames.data(), 6, 3 * face.num_vertices()));
  // Frames of another width are refused naming them.
  try {
    from_fit.vertices(frames.data(), 1, 30, "clip.npy");
    FAIL() << "a frame width that is not the template's was accepted";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("clip.npy"), std::string::npos) << e.what();
  }
}

class CharacterRig : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string facecap = test::shared_path(kFacecap);
    if (facecap.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
    dir_ = test::temp_dir("character_rig");
    rig_ = dir_ + "/facecap.glb";
    fs::copy_file(facecap, rig_, fs::copy_options::overwrite_existing);
  }
  std::string dir_, rig_;
};

TEST_F(CharacterRig, WeightsAreTheRigSolveOfTheRetargetedFramesWholeOrStreamed) {
  const io::Mesh face = bundled_face();
  character::CharacterOptions o;
  o.rig = rig_;
  const character::Character c(face, "synth_face.ply", o);
  ASSERT_TRUE(c.has_rig());
  EXPECT_EQ(c.target_vertices(), c.rig().num_vertices());
  EXPECT_EQ(c.target_mesh(), "head");
  const int64_t T = 12, W = 3 * face.num_vertices();
  const std::vector<float> frames = jaw_frames(face, T);
  const rig::Solution s = c.weights(frames.data(), T, W);
  const std::vector<float> target = c.vertices(frames.data(), T, W);
  const rig::Solution direct = c.rig().solve(target.data(), T, 3 * c.target_vertices());
  EXPECT_EQ(s.weights, direct.weights);
  EXPECT_EQ(s.names, c.rig().names());
  // The jaw opens the rig's jawOpen.
  const auto jaw = std::find(s.names.begin(), s.names.end(), "jawOpen") - s.names.begin();
  ASSERT_LT(jaw, static_cast<long>(s.names.size()));
  EXPECT_GT(s.frame(T / 2)[jaw], s.frame(0)[jaw] + 0.03f);

  character::Character::Stream stream = c.stream();
  for (int64_t t = 0; t < T; ++t) {
    const std::vector<float> w = stream.weights_next(frames.data() + t * W);
    ASSERT_EQ(w.size(), s.names.size());
    for (size_t k = 0; k < w.size(); ++k) EXPECT_NEAR(w[k], s.frame(t)[k], 1e-6) << "frame " << t << " target " << k;
  }
  stream.reset();  // a reset stream starts from rest again
  EXPECT_EQ(stream.weights_next(frames.data()), std::vector<float>(s.frame(0), s.frame(0) + s.names.size()));

  // The whole scene for pictures: the head as given, then the eyes and the teeth moved with it
  // (facecap's teeth are one upper arch: they follow the skull, which the jaw does not move).
  const character::SceneAnimation scene = character::scene_animation(c, target.data(), T);
  EXPECT_EQ(scene.meshes, (std::vector<std::string>{"head", "eyeLeft", "eyeRight", "teeth"}));
  ASSERT_EQ(scene.num_vertices, c.target_vertices() + 530 + 530 + 614);
  ASSERT_EQ(scene.frames.size(), static_cast<size_t>(T * scene.num_vertices * 3));
  const size_t head = static_cast<size_t>(3 * c.target_vertices());
  for (int64_t t : {int64_t(0), T / 2}) {
    const float* f = scene.frames.data() + t * 3 * scene.num_vertices;
    EXPECT_TRUE(std::equal(f, f + head, target.data() + t * static_cast<int64_t>(head))) << "frame " << t;
    // The others: near their rest, as the skull stays still when only the jaw moves.
    const float* rest = scene.frames.data();
    float drift = 0;
    for (size_t k = head; k < static_cast<size_t>(3 * scene.num_vertices); ++k) drift = std::max(drift, std::fabs(f[k] - rest[k]));
    EXPECT_LT(drift, 0.05f) << "frame " << t;
  }
  for (int32_t i : scene.triangles) ASSERT_LT(i, scene.num_vertices);

  // The cached fit is reused, and given as --fit it is accepted for this rig.
  character::CharacterOptions with_fit = o;
  with_fit.fit = c.fit_origin().path;
  ASSERT_FALSE(with_fit.fit.empty());
  EXPECT_EQ(character::Character(face, "synth_face.ply", with_fit).weights(frames.data(), T, W).weights, s.weights);
}

TEST_F(CharacterRig, RefusesAFitOfAnotherMeshAndATargetlessRig) {
  const io::Mesh face = bundled_face();
  // A FIT of the face onto another mesh (one triangle, nothing moves): valid, but not the rig's.
  retarget::Fit other;
  const io::Mesh triangle{{0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}};
  other.source = retarget::identity_of(face);
  other.target = retarget::identity_of(triangle);
  other.source_rest = face.vertices;
  other.target_rest = triangle.vertices;
  other.target_triangles = triangle.faces;
  other.corner = {0, 1, 2, 0, 1, 2, 0, 1, 2};
  other.bary = {1, 0, 0, 1, 0, 0, 1, 0, 0};
  other.offset = {0, 0, 0};
  other.weight = {0, 0, 0};
  const std::string other_fit = dir_ + "/triangle.fit";
  retarget::write_fit(other_fit, other);
  character::CharacterOptions o;
  o.rig = rig_;
  o.fit = other_fit;
  try {
    character::Character c(face, "synth_face.ply", o);
    FAIL() << "a FIT of another mesh was accepted for the rig";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("not the rig's mesh"), std::string::npos) << e.what();
  }
  // As a target of its own it is taken (no rig), and has no rig to solve.
  character::CharacterOptions by_fit;
  by_fit.target = other_fit;
  const character::Character plain(face, "synth_face.ply", by_fit);
  EXPECT_EQ(plain.target_vertices(), 3);
  EXPECT_THROW(plain.rig(), Error);
  // A FIT made for another model's template (another vertex count) is refused naming it.
  const io::Mesh small{std::vector<float>(face.vertices.begin(), face.vertices.begin() + 300), {0, 1, 2}};
  try {
    character::Character c(small, "small.ply", by_fit);
    FAIL() << "a FIT of another template was accepted";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("triangle.fit"), std::string::npos) << e.what();
  }
  // A rig file without morph targets.
  const std::string plain_mesh = dir_ + "/plain.ply";
  io::write_ply(plain_mesh, face);
  o.fit.clear();
  o.rig = plain_mesh;
  EXPECT_THROW(character::Character(face, "synth_face.ply", o), FormatError);
}

}  // namespace
}  // namespace codetalker
