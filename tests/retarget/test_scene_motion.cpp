// retarget::SceneMotion: a scene's other meshes moved with its head. On facecap.glb (eyes,
// head, one upper arch of teeth): what follows what, the lip line, the upper teeth and eyes
// still while the jaw opens; known answers: a jaw opened by a known rigid rotation carries a
// lower arch exactly, a head turned rigidly carries eyes and teeth exactly; names; errors.
#include <gtest/gtest.h>

#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget/scene_motion.h"
#include "test_support.h"

namespace {

using codetalker::io::Scene;
using codetalker::io::SceneMesh;
using codetalker::retarget::Follow;
using codetalker::retarget::RigidMotion;
using codetalker::retarget::SceneMotion;

constexpr const char* kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

size_t index_of(const Scene& s, const std::string& name) {
  for (size_t i = 0; i < s.meshes.size(); ++i)
    if (s.meshes[i].name == name) return i;
  ADD_FAILURE() << "no mesh " << name;
  return 0;
}

const std::vector<float>& target(const SceneMesh& m, const std::string& name) {
  for (const auto& t : m.targets)
    if (t.name == name) return t.deltas;
  ADD_FAILURE() << "no target " << name;
  return m.targets.front().deltas;
}

double max_distance(const std::vector<float>& a, const std::vector<float>& b) {
  double worst = 0;
  for (size_t i = 0; i < a.size(); i += 3)
    worst = std::max(worst, std::sqrt(std::pow(a[i] - b[i], 2) + std::pow(a[i + 1] - b[i + 1], 2) + std::pow(a[i + 2] - b[i + 2], 2)));
  return worst;
}

// x' = R (x - pivot) + pivot + shift, R a rotation of `degrees` about `axis` (unit).
RigidMotion turn(const double axis[3], double degrees, const double pivot[3], const double shift[3]) {
  const double norm = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  const double a = degrees * M_PI / 180, c = std::cos(a), s = std::sin(a), x = axis[0] / norm, y = axis[1] / norm,
               z = axis[2] / norm;
  RigidMotion r;
  const double R[9] = {c + x * x * (1 - c),     x * y * (1 - c) - z * s, x * z * (1 - c) + y * s,
                       y * x * (1 - c) + z * s, c + y * y * (1 - c),     y * z * (1 - c) - x * s,
                       z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)};
  for (int i = 0; i < 9; ++i) r.rotation[i] = R[i];
  for (int i = 0; i < 3; ++i)
    r.translation[i] = pivot[i] + shift[i] - (R[3 * i] * pivot[0] + R[3 * i + 1] * pivot[1] + R[3 * i + 2] * pivot[2]);
  return r;
}

class SceneMotionFacecap : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string path = codetalker::test::shared_path(kFacecap);
    if (path.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
    scene_ = codetalker::io::read_scene(path);
    head_ = index_of(scene_, "head");
    teeth_ = index_of(scene_, "teeth");
    diagonal_ = 3.3;  // facecap's head: about 1.9 × 2.3 × 2.4 units
  }
  // The scene with a lower arch added to the teeth mesh: the upper arch mirrored below `lip`.
  Scene with_lower_arch(double lip) const {
    Scene s = scene_;
    SceneMesh& t = s.meshes[teeth_];
    const int32_t V = int32_t(t.num_vertices());
    const std::vector<float> upper = t.positions;
    for (size_t i = 0; i < upper.size(); i += 3) t.positions.insert(t.positions.end(), {upper[i], float(2 * lip - upper[i + 1]), upper[i + 2]});
    const std::vector<int32_t> tri = t.triangles;
    for (size_t i = 0; i < tri.size(); i += 3) t.triangles.insert(t.triangles.end(), {tri[i] + V, tri[i + 2] + V, tri[i + 1] + V});
    return s;
  }
  Scene scene_;
  size_t head_ = 0, teeth_ = 0;
  double diagonal_ = 1;
};

TEST_F(SceneMotionFacecap, UpperTeethAndEyesFollowTheSkullAndStayWhenTheJawOpens) {
  const SceneMotion motion(scene_, head_, scene_.meshes[head_].positions);
  ASSERT_EQ(motion.num_meshes(), 4u);
  // The lips meet at y ≈ -0.42 on facecap's midline (the chin moves with jawOpen below it).
  EXPECT_NEAR(motion.lip_height(), -0.42, 0.02);
  for (const char* eye : {"eyeLeft", "eyeRight"})
    for (Follow f : motion.follow(index_of(scene_, eye))) ASSERT_EQ(f, Follow::Skull) << eye;
  // facecap's teeth are one upper arch of 14 pieces: all above the lip line.
  for (Follow f : motion.follow(teeth_)) ASSERT_EQ(f, Follow::Skull);
  EXPECT_FALSE(motion.has_jaw());
  EXPECT_NE(motion.describe().find("0 of 14 pieces below the lip line"), std::string::npos) << motion.describe();

  // jawOpen at -0.8 … 1 (closing past the rest too), with a smile: nothing but the head moves.
  for (const float w : {1.0f, 0.4f, -0.8f}) {
    std::vector<float> frame = scene_.meshes[head_].positions;
    const std::vector<float>& jaw = target(scene_.meshes[head_], "jawOpen");
    const std::vector<float>& smile = target(scene_.meshes[head_], "mouthSmile_L");
    for (size_t i = 0; i < frame.size(); ++i) frame[i] += w * jaw[i] + 0.5f * smile[i];
    std::vector<std::vector<float>> pose;
    motion.pose(frame.data(), pose);
    ASSERT_EQ(pose.size(), 4u);
    EXPECT_EQ(pose[head_], frame);
    for (size_t m = 0; m < 4; ++m)
      if (m != head_) {
        EXPECT_LT(max_distance(pose[m], scene_.meshes[m].positions), 1e-5 * diagonal_) << scene_.meshes[m].name << " " << w;
      }
  }
}

TEST_F(SceneMotionFacecap, ALowerArchFollowsAJawOpenedByAKnownRotation) {
  const double lip = -0.42;
  const Scene s = with_lower_arch(lip);
  const SceneMotion motion(s, head_, s.meshes[head_].positions);
  ASSERT_TRUE(motion.has_jaw());
  const std::vector<Follow>& f = motion.follow(teeth_);
  const size_t V = f.size() / 2;
  for (size_t i = 0; i < V; ++i) ASSERT_EQ(f[i], Follow::Skull) << i;
  for (size_t i = V; i < f.size(); ++i) ASSERT_EQ(f[i], Follow::Jaw) << i;
  EXPECT_NE(motion.describe().find("14 of 28 pieces below the lip line"), std::string::npos) << motion.describe();

  // The jaw: everything of the head below the lips turns 12° about a lateral hinge
  // behind the teeth (facecap's x axis, at the height of the lips, well behind them).
  const double axis[3] = {1, 0, 0}, pivot[3] = {0, -0.35, -0.3}, none[3] = {0, 0, 0};
  const RigidMotion known = turn(axis, 12, pivot, none);
  std::vector<float> frame = s.meshes[head_].positions;
  for (size_t i = 0; i < frame.size(); i += 3)
    if (frame[i + 1] < lip) known.apply(&frame[i], 1, &frame[i]);
  std::vector<std::vector<float>> pose;
  motion.pose(frame.data(), pose);
  std::vector<float> expected = s.meshes[teeth_].positions;
  known.apply(expected.data() + 3 * V, int64_t(V), expected.data() + 3 * V);
  const std::vector<float>& rest = s.meshes[teeth_].positions;
  const double moved = max_distance(std::vector<float>(expected.begin() + 3 * long(V), expected.end()),
                                    std::vector<float>(rest.begin() + 3 * long(V), rest.end()));
  EXPECT_GT(moved, 0.1);  // the lower arch really moves
  EXPECT_LT(max_distance(pose[teeth_], expected), 0.01 * moved);
  for (const char* eye : {"eyeLeft", "eyeRight"})
    EXPECT_LT(max_distance(pose[index_of(s, eye)], s.meshes[index_of(s, eye)].positions), 1e-4 * diagonal_);

  // facecap's own jawOpen (not rigid: the lips stretch) carries the lower arch down and back
  // with the chin, about as far as the head's lower mouth moves.
  frame = s.meshes[head_].positions;
  const std::vector<float>& jaw = target(s.meshes[head_], "jawOpen");
  for (size_t i = 0; i < frame.size(); ++i) frame[i] += jaw[i];
  motion.pose(frame.data(), pose);
  double dy = 0, dz = 0;
  for (size_t i = 3 * V; i < rest.size(); i += 3) dy += pose[teeth_][i + 1] - rest[i + 1], dz += pose[teeth_][i + 2] - rest[i + 2];
  dy /= double(V), dz /= double(V);
  // The head's inner lower mouth (v2671, behind the lower lip) moves by (-0.01, -0.34, -0.28).
  EXPECT_LT(dy, -0.2);
  EXPECT_GT(dy, -0.5);
  EXPECT_LT(dz, 0.0);
  for (size_t i = 0; i < 3 * V; ++i) ASSERT_NEAR(pose[teeth_][i], rest[i], 1e-3 * diagonal_);
}

TEST_F(SceneMotionFacecap, AHeadTurnedRigidlyCarriesEyesAndTeeth) {
  const Scene s = with_lower_arch(-0.42);
  const SceneMotion motion(s, head_, s.meshes[head_].positions);
  const double axis[3] = {0.267, 0.802, 0.535}, pivot[3] = {0, 0, 0}, shift[3] = {0.3, -0.2, 0.5};
  const RigidMotion known = turn(axis, 25, pivot, shift);
  std::vector<float> frame = s.meshes[head_].positions;
  known.apply(frame.data(), int64_t(frame.size() / 3), frame.data());
  RigidMotion skull, jaw;
  motion.rigid_motions(frame.data(), &skull, &jaw);
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(skull.rotation[i], known.rotation[i], 1e-5);
  const std::vector<std::vector<float>> clip = motion.animate(frame.data(), 1);
  for (size_t m = 0; m < s.meshes.size(); ++m) {
    std::vector<float> expected = m == head_ ? frame : s.meshes[m].positions;
    if (m != head_) known.apply(expected.data(), int64_t(expected.size() / 3), expected.data());
    EXPECT_LT(max_distance(clip[m], expected), 1e-4 * diagonal_) << s.meshes[m].name;
  }
}

TEST_F(SceneMotionFacecap, AHeadWithMoreVerticesThanTheScenesIsTheOneAnimated) {
  // A fit that cut the mouth seam writes more head vertices than the file holds.
  std::vector<float> cut = scene_.meshes[head_].positions;
  cut.insert(cut.end(), cut.begin(), cut.begin() + 30);
  const SceneMotion motion(scene_, head_, cut);
  EXPECT_EQ(motion.head_vertices(), scene_.meshes[head_].num_vertices() + 10);
  EXPECT_EQ(motion.follow(head_).size(), size_t(motion.head_vertices()));
  const std::vector<std::vector<float>> clip = motion.animate(cut.data(), 1);
  EXPECT_EQ(clip[head_], cut);
  EXPECT_THROW(SceneMotion(scene_, 7, cut), codetalker::Error);
  EXPECT_THROW(SceneMotion(scene_, head_, {}), codetalker::Error);
}

TEST(SceneMotion, NamesSayWhatFollowsTheJaw) {
  // A sphere for a head (y up, facing +z) and small boxes named like the parts of a
  // character, just inside it at the mouth.
  SceneMesh head;
  head.name = "head";
  const int n = 40;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j < n; ++j) {
      const double th = M_PI * i / n, ph = 2 * M_PI * j / n;
      head.positions.insert(head.positions.end(), {float(std::sin(th) * std::sin(ph)), float(std::cos(th)), float(std::sin(th) * std::cos(ph))});
    }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const int a = i * n + j, b = i * n + (j + 1) % n;
      head.triangles.insert(head.triangles.end(), {a, a + n, b, b, a + n, b + n});
    }
  auto box = [](const std::string& name) {
    SceneMesh m;
    m.name = name;
    for (int i = 0; i < 8; ++i)
      m.positions.insert(m.positions.end(), {float(i & 1 ? 0.1 : -0.1), float(-0.5 + (i & 2 ? 0.1 : -0.1)), float(0.7 + (i & 4 ? 0.1 : -0.1))});
    m.triangles = {0, 1, 2, 1, 3, 2, 4, 6, 5, 5, 6, 7, 0, 4, 1, 1, 4, 5, 2, 3, 6, 3, 7, 6, 0, 2, 4, 2, 6, 4, 1, 5, 3, 3, 5, 7};
    return m;
  };
  Scene s;
  s.path = "sphere";
  s.meshes.push_back(head);
  for (const char* name : {"Tongue", "lowerTeeth", "teeth_upper", "EyeLashes", "eye_L", "hat"}) s.meshes.push_back(box(name));
  const SceneMotion motion(s, 0, s.meshes[0].positions);
  const Follow expected[] = {Follow::Head, Follow::Jaw, Follow::Jaw, Follow::Skull, Follow::Skull, Follow::Skull, Follow::Skull};
  for (size_t m = 0; m < s.meshes.size(); ++m) EXPECT_EQ(motion.follow(m).front(), expected[m]) << s.meshes[m].name;
}

}  // namespace
