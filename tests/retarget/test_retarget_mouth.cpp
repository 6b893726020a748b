// The mouth in a fit: joined lips cut along the fitted source's lip line (and kept with
// cut = false), the cut recorded in the FIT; the default landmark sets of the bundled
// templates, and landmarks that name only a target.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "codetalker/retarget.h"
#include "test_support.h"

namespace {

namespace synth = codetalker::data::synth;
namespace rt = codetalker::retarget;

// The bundled head with its lips welded into one sheet: every lower-lip seam vertex
// replaced by the upper-lip vertex it coincides with (a scan's joined lips).
codetalker::io::Mesh welded(const synth::Face& face) {
  codetalker::io::Mesh m = face.mesh;
  for (int32_t& v : m.faces)
    for (const auto& [upper, lower] : face.mouth_seam)
      if (v == lower) v = static_cast<int32_t>(upper);
  return m;
}

std::vector<float> jaw_open(const synth::Face& face, float w) {
  std::vector<float> out(face.mesh.vertices.size());
  std::array<float, synth::kNumChannels> weights{};
  weights[synth::kJaw] = w;
  synth::deform(face, weights, out.data());
  return out;
}

double gap(const float* v, int64_t a, int64_t b) {
  return std::sqrt(std::pow(v[3 * a] - v[3 * b], 2) + std::pow(v[3 * a + 1] - v[3 * b + 1], 2) + std::pow(v[3 * a + 2] - v[3 * b + 2], 2));
}

// The largest ratio of an edge's length in `pose` to its length in `rest`.
double max_stretch(const float* rest, const float* pose, const std::vector<int32_t>& triangles) {
  double most = 0;
  for (size_t t = 0; t < triangles.size(); t += 3)
    for (size_t k = 0; k < 3; ++k) {
      const int64_t a = triangles[t + k], b = triangles[t + (k + 1) % 3];
      const double r = gap(rest, a, b);
      if (r > 0) most = std::max(most, gap(pose, a, b) / r);
    }
  return most;
}

TEST(RetargetMouth, JoinedLipsAreCutAndOpen) {
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const codetalker::io::Mesh target = welded(face);
  const int64_t vt = target.num_vertices();
  const rt::Fit f = rt::fit(face.mesh, "synth", target, "welded.ply", "", {});
  EXPECT_EQ(f.report.mouth.state, "lips joined") << rt::describe(f.report);
  ASSERT_TRUE(f.report.mouth.cut);
  EXPECT_GT(f.report.mouth.cut_vertices, 10);
  EXPECT_EQ(static_cast<int64_t>(f.cut_copies.size()), f.report.mouth.cut_vertices);
  EXPECT_EQ(static_cast<int64_t>(f.target_rest.size() / 3), vt + f.report.mouth.cut_vertices);
  EXPECT_EQ(f.target, rt::identity_of(target));  // the identity stays the original mesh's

  // The central upper-lip vertex kept the upper lip; its copy took the lower: they part.
  const auto at = std::find(f.cut_copies.begin(), f.cut_copies.end(), static_cast<int32_t>(face.upper_lip_mid));
  ASSERT_NE(at, f.cut_copies.end());
  const int64_t copy = vt + (at - f.cut_copies.begin());
  const rt::Retarget r(f);
  EXPECT_EQ(r.target_vertices(), vt + f.report.mouth.cut_vertices);
  const std::vector<float> open = jaw_open(face, 1);
  std::vector<float> out(f.target_rest.size());
  r.apply_frame(open.data(), out.data());
  const double source_gap = gap(open.data(), face.upper_lip_mid, face.lower_lip_mid);
  ASSERT_GT(source_gap, 0);
  EXPECT_NEAR(gap(out.data(), face.upper_lip_mid, copy), source_gap, 0.1 * source_gap);
  // No triangle spans the opened lips: no edge stretches more than the source's own do.
  EXPECT_LT(max_stretch(f.target_rest.data(), out.data(), f.target_triangles),
            1.1 * max_stretch(face.mesh.vertices.data(), open.data(), face.mesh.faces));

  // The FIT keeps the cut; it reads back checked against the original target.
  const std::string dir = codetalker::test::temp_dir("retarget_mouth");
  rt::write_fit(dir + "/welded.fit", f);
  const rt::Fit back = rt::read_fit(dir + "/welded.fit");
  EXPECT_EQ(back.cut_copies, f.cut_copies);
  EXPECT_EQ(back.target_triangles, f.target_triangles);
  EXPECT_TRUE(back.report.mouth.cut);
  {  // a cut vertex moved off the vertex it copies is refused
    std::ifstream in(dir + "/welded.fit");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const size_t cuts = text.find("\"cut_copies\":[") + 14;
    const size_t end = text.find_first_of(",]", cuts);
    text.replace(cuts, end - cuts, std::to_string((std::stoi(text.substr(cuts, end - cuts)) + 1) % vt));
    std::ofstream(dir + "/moved.fit") << text;
  }
  EXPECT_THROW(rt::read_fit(dir + "/moved.fit"), codetalker::FormatError);

  // cut = false keeps the mesh as it is.
  rt::FitOptions keep;
  keep.cut = false;
  const rt::Fit uncut = rt::fit(face.mesh, "synth", target, "welded.ply", "", keep);
  EXPECT_EQ(uncut.report.mouth.state, "lips joined");
  EXPECT_FALSE(uncut.report.mouth.cut);
  EXPECT_TRUE(uncut.cut_copies.empty());
  EXPECT_EQ(static_cast<int64_t>(uncut.target_rest.size() / 3), vt);
  EXPECT_EQ(uncut.target_triangles, target.faces);
  // The report says why it was not cut: the option, not a failed cut.
  EXPECT_EQ(uncut.report.mouth.not_cut, "--no-cut");
  EXPECT_NE(rt::describe(uncut.report).find("not cut (--no-cut)"), std::string::npos) << rt::describe(uncut.report);
  EXPECT_TRUE(f.report.mouth.not_cut.empty());  // the default fit cut it
}

TEST(RetargetMouth, OpenLipsAreNotCut) {
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const rt::Fit f = rt::fit(face.mesh, "synth", face.mesh, "synth.ply", "", {});
  EXPECT_EQ(f.report.mouth.state, "open slit") << rt::describe(f.report);
  EXPECT_FALSE(f.report.mouth.cut);
  EXPECT_GT(f.report.mouth.upper, 0);
  EXPECT_GT(f.report.mouth.lower, 0);
  EXPECT_NE(rt::report_json(f).find("\"mouth\""), std::string::npos);
  EXPECT_NE(rt::describe(f.report).find("mouth: open slit"), std::string::npos);
}

TEST(RetargetLandmarks, DefaultSetsOfTheBundledTemplates) {
  const std::string dir = codetalker::test::source_dir() + "/models/landmarks";
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const std::vector<rt::Landmark> synth_set = rt::default_landmarks(dir, face.mesh.num_vertices());
  ASSERT_EQ(synth_set.size(), 10u);
  auto vertex = [](const std::vector<rt::Landmark>& set, const std::string& name) {
    for (const auto& l : set)
      if (l.name == name) return l.source_vertex;
    return int64_t(-1);
  };
  EXPECT_EQ(vertex(synth_set, "upper_lip"), face.upper_lip_mid);
  EXPECT_EQ(vertex(synth_set, "lower_lip"), face.lower_lip_mid);
  // The nose tip is the head's frontmost point; the mouth corners lie left and right of the lips.
  const auto& v = face.mesh.vertices;
  const int64_t nose = vertex(synth_set, "nose_tip");
  for (int64_t i = 0; i < face.mesh.num_vertices(); ++i) EXPECT_LE(v[3 * i + 2], v[3 * nose + 2] + 1e-6);
  EXPECT_LT(v[3 * vertex(synth_set, "mouth_right")], v[3 * face.upper_lip_mid] - 0.01);
  EXPECT_GT(v[3 * vertex(synth_set, "mouth_left")], v[3 * face.upper_lip_mid] + 0.01);
  for (int64_t n : {int64_t(5023), int64_t(23370)}) {
    const auto set = rt::default_landmarks(dir, n);
    EXPECT_EQ(set.size(), 10u) << n;
    for (const auto& l : set) EXPECT_TRUE(l.source_vertex >= 0 && l.source_vertex < n) << l.name;
  }
  EXPECT_TRUE(rt::default_landmarks(dir, 1234).empty());

  // A landmarks file that names only targets takes the sources from the set.
  const std::string tmp = codetalker::test::temp_dir("retarget_landmarks");
  std::ofstream(tmp + "/named.json") << R"([{"name": "nose_tip", "target": 7}, {"name": "chin", "target": [0, 1, 2]},
    {"name": "mouth_left", "target": 9}])";
  const auto named = rt::read_landmarks(tmp + "/named.json", face.mesh.num_vertices(), 100, synth_set);
  ASSERT_EQ(named.size(), 3u);
  EXPECT_EQ(named[0].source_vertex, nose);
  EXPECT_EQ(named[0].target_vertex, 7);
  EXPECT_EQ(named[1].target_vertex, -1);
  EXPECT_EQ(named[1].target_point[2], 2);
  std::ofstream(tmp + "/unknown.json") << R"([{"name": "ear_lobe", "target": 7}, {"name": "chin", "target": 1}, {"name": "nose_tip", "target": 2}])";
  try {
    rt::read_landmarks(tmp + "/unknown.json", face.mesh.num_vertices(), 100, synth_set);
    ADD_FAILURE() << "an unknown name was accepted";
  } catch (const codetalker::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("ear_lobe"), std::string::npos) << e.what();
  }
  EXPECT_THROW(rt::read_landmarks(tmp + "/named.json", face.mesh.num_vertices(), 100), codetalker::FormatError);  // no set
}

}  // namespace
