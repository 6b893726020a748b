// The bundled head's motion onto real heads of other topologies (shared/ assets), fitted
// automatically: the face residual, the mouth following the source's, the scalp still;
// and the CLI's retarget fit/apply with bad input (exit 1 naming the file, nothing written).
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "codetalker/data/synth.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "test_support.h"

namespace {

namespace synth = codetalker::data::synth;
namespace rt = codetalker::retarget;

// Jaw opening twice over the clip, with some rounding and spreading.
std::vector<float> clip(const synth::Face& face, int frames) {
  std::vector<float> out(static_cast<size_t>(frames) * face.mesh.vertices.size());
  for (int t = 0; t < frames; ++t) {
    std::array<float, synth::kNumChannels> w{};
    w[synth::kJaw] = static_cast<float>(0.5 * (1 - std::cos(4 * M_PI * t / frames)));
    w[synth::kRound] = static_cast<float>(std::max(0.0, 0.4 * std::sin(2 * M_PI * t / frames)));
    w[synth::kSpread] = static_cast<float>(std::max(0.0, -0.4 * std::sin(2 * M_PI * t / frames)));
    synth::deform(face, w, out.data() + static_cast<size_t>(t) * face.mesh.vertices.size());
  }
  return out;
}

// max_stretch: the largest an edge of the target may stretch at the most open frame (a
// target vertex of one lip that followed the other lip stretches its triangles across the
// opened mouth into strands); 0: not checked.
// options: the fit's (landmarks).
// max_strands: the most edge sides that may stretch more than 3x there (-1: not checked).
void check_real_head(const std::string& path, const std::string& mesh_name, double max_stretch = 0,
                     const rt::FitOptions& options = {}, int max_strands = -1) {
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const codetalker::io::Mesh bundled = codetalker::io::read_mesh(codetalker::test::source_dir() + "/models/synth_face.ply");
  ASSERT_EQ(bundled.num_vertices(), face.mesh.num_vertices());  // the bundled head is the default synthetic face
  const codetalker::io::Scene scene = codetalker::io::read_scene(path);
  const auto& target = scene.meshes[codetalker::io::pick_scene_mesh(scene, mesh_name)];
  const rt::Fit f = rt::fit(face.mesh, "synth_face", target.as_mesh(), path, target.name, options);
  EXPECT_LE(f.report.face.mean, 1.5) << rt::describe(f.report);
  const rt::Retarget r(f);
  const int frames = 24;
  const std::vector<float> src = clip(face, frames);
  const std::vector<float> out = r.apply(src.data(), frames, static_cast<int64_t>(face.mesh.vertices.size()));
  const int64_t vt = r.target_vertices();
  // The source's aperture: its central seam pair. The target's: at the frame the source
  // opens most, the vertex moving down most (the lower lip) and, within 3 % of the diagonal
  // of it and above it, the one moving down least (the upper lip).
  auto dist = [](const float* a, const float* b) {
    return std::sqrt(std::pow(a[0] - b[0], 2) + std::pow(a[1] - b[1], 2) + std::pow(a[2] - b[2], 2));
  };
  const size_t vs3 = face.mesh.vertices.size();
  std::vector<double> source_gap, target_gap;
  for (int t = 0; t < frames; ++t)
    source_gap.push_back(dist(&src[t * vs3 + 3 * face.upper_lip_mid], &src[t * vs3 + 3 * face.lower_lip_mid]));
  const int open = static_cast<int>(std::max_element(source_gap.begin(), source_gap.end()) - source_gap.begin());
  const double up[3] = {f.rotation[1], f.rotation[4], f.rotation[7]};  // the source's y in the target frame
  auto rise = [&](int64_t j) {
    double h = 0;
    for (int c = 0; c < 3; ++c) h += up[c] * (out[static_cast<size_t>(open * 3 * vt + 3 * j + c)] - f.target_rest[static_cast<size_t>(3 * j + c)]);
    return h;
  };
  int64_t lower = 0, upper = -1;
  for (int64_t j = 1; j < vt; ++j)
    if (rise(j) < rise(lower)) lower = j;
  auto height = [&](int64_t j) {
    return up[0] * f.target_rest[static_cast<size_t>(3 * j)] + up[1] * f.target_rest[static_cast<size_t>(3 * j + 1)] +
           up[2] * f.target_rest[static_cast<size_t>(3 * j + 2)];
  };
  for (int64_t j = 0; j < vt; ++j)  // above the lower lip at rest, near it
    if (height(j) >= height(lower) &&
        dist(&f.target_rest[static_cast<size_t>(3 * j)], &f.target_rest[static_cast<size_t>(3 * lower)]) < 0.03 * f.report.target_diagonal &&
        (upper < 0 || rise(j) > rise(upper)))
      upper = j;
  ASSERT_GE(upper, 0);
  for (int t = 0; t < frames; ++t)
    target_gap.push_back(dist(&out[static_cast<size_t>(t * 3 * vt + 3 * upper)], &out[static_cast<size_t>(t * 3 * vt + 3 * lower)]));
  if (max_stretch > 0) {
    double most = 0;
    int strands = 0;  // edges (each counted from both its triangles) stretched more than 3x
    for (size_t t = 0; t < f.target_triangles.size(); t += 3)
      for (size_t k = 0; k < 3; ++k) {
        const int64_t a = f.target_triangles[t + k], b = f.target_triangles[t + (k + 1) % 3];
        const double rest = dist(&f.target_rest[static_cast<size_t>(3 * a)], &f.target_rest[static_cast<size_t>(3 * b)]);
        if (rest <= 0) continue;
        const double s = dist(&out[static_cast<size_t>(open * 3 * vt + 3 * a)], &out[static_cast<size_t>(open * 3 * vt + 3 * b)]) / rest;
        most = std::max(most, s), strands += s > 3;
      }
    std::printf("%s: largest stretch %.2f, %d edge sides over 3x\n", path.c_str(), most, strands);
    if (max_strands >= 0) {
      EXPECT_LE(strands, max_strands) << rt::describe(f.report);
    }
    EXPECT_LE(most, max_stretch) << "triangles stretched across the opened lips (" << strands << " edge sides over 3x)\n"
                                 << rt::describe(f.report);
  }
  EXPECT_GT(target_gap[static_cast<size_t>(open)] - target_gap[0], 0.01 * f.report.target_diagonal);  // the mouth opens
  EXPECT_GE(codetalker::test::correlation(source_gap, target_gap), 0.9);
  // The top of the head (highest along the source's up axis, in the target's frame) stays still.
  int64_t top = 0;
  double best = -1e300;
  for (int64_t j = 0; j < vt; ++j) {
    const double h = up[0] * f.target_rest[3 * j] + up[1] * f.target_rest[3 * j + 1] + up[2] * f.target_rest[3 * j + 2];
    if (h > best) best = h, top = j;
  }
  double lip_motion = 0, top_motion = 0;
  for (int t = 0; t < frames; ++t) {
    lip_motion += dist(&out[static_cast<size_t>(t * 3 * vt + 3 * lower)], &f.target_rest[static_cast<size_t>(3 * lower)]);
    top_motion += dist(&out[static_cast<size_t>(t * 3 * vt + 3 * top)], &f.target_rest[static_cast<size_t>(3 * top)]);
  }
  EXPECT_GT(lip_motion, 0);
  EXPECT_LE(top_motion, 0.02 * lip_motion);
}

TEST(RetargetHeads, BundledHeadOntoFlameSample) {
  CT_REQUIRE_SHARED(path, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  check_real_head(path, "");
}

TEST(RetargetHeads, BundledHeadOntoBiwiScan) {
  CT_REQUIRE_SHARED(path, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  // Its joined lips cut between its own lips and opened: the largest stretch 4.97 (its inner
  // lip walls at the corners; docs/RETARGET.md, Limits).
  check_real_head(path, "", /*max_stretch=*/6.0);
}

// BIWI.ply's lips are joined and its automatic registration leaves the source's mouth at the
// base of the nose: the lips' junction found on the scan holds the source's lips there, so the
// cut runs between BIWI's own central lip vertices (its template's landmark set names them;
// before, it ran above the upper one) and those two part as the source's lips do.
TEST(RetargetHeads, BiwiScanIsCutBetweenItsLips) {
  CT_REQUIRE_SHARED(path, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  int64_t upper = -1, lower = -1;
  for (const auto& l : rt::default_landmarks(codetalker::test::source_dir() + "/models/landmarks", 23370)) {
    if (l.name == "upper_lip") upper = l.source_vertex;
    if (l.name == "lower_lip") lower = l.source_vertex;
  }
  ASSERT_GE(upper, 0);
  ASSERT_GE(lower, 0);
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const codetalker::io::Mesh biwi = codetalker::io::read_mesh(path);
  const rt::Fit f = rt::fit(face.mesh, "synth_face", biwi, path, "", {});
  ASSERT_TRUE(f.report.mouth.cut) << rt::describe(f.report);
  ASSERT_GT(f.cut_copies.size(), 10u);
  const double up[3] = {f.rotation[1], f.rotation[4], f.rotation[7]};
  auto height = [&](const float* p) { return up[0] * p[0] + up[1] * p[1] + up[2] * p[2]; };
  double cut = 0;
  for (size_t k = 0; k < f.cut_copies.size(); ++k) cut += height(&f.target_rest[3 * (biwi.num_vertices() + k)]);
  cut /= static_cast<double>(f.cut_copies.size());
  const double h_upper = height(&biwi.vertices[3 * upper]), h_lower = height(&biwi.vertices[3 * lower]);
  EXPECT_LT(cut, h_upper) << "the cut runs above BIWI's upper lip";
  EXPECT_GT(cut, h_lower) << "the cut runs below BIWI's lower lip";
  // They part: at the source's most open frame by at least half the source's aperture
  // (scaled into BIWI's units).
  const rt::Retarget r(f);
  const int frames = 24;
  const std::vector<float> src = clip(face, frames);
  const std::vector<float> out = r.apply(src.data(), frames, static_cast<int64_t>(face.mesh.vertices.size()));
  const int64_t vt = r.target_vertices();
  const size_t vs3 = face.mesh.vertices.size();
  auto gap = [](const float* a, const float* b) {
    return std::sqrt(std::pow(a[0] - b[0], 2) + std::pow(a[1] - b[1], 2) + std::pow(a[2] - b[2], 2));
  };
  double source_open = 0, biwi_open = 0;
  const double source_rest = gap(&face.mesh.vertices[3 * face.upper_lip_mid], &face.mesh.vertices[3 * face.lower_lip_mid]);
  const double biwi_rest = gap(&biwi.vertices[3 * upper], &biwi.vertices[3 * lower]);
  for (int t = 0; t < frames; ++t) {
    const double s = gap(&src[t * vs3 + 3 * face.upper_lip_mid], &src[t * vs3 + 3 * face.lower_lip_mid]) - source_rest;
    if (s <= source_open) continue;
    source_open = s;
    biwi_open = gap(&out[static_cast<size_t>(t * 3 * vt + 3 * upper)], &out[static_cast<size_t>(t * 3 * vt + 3 * lower)]) - biwi_rest;
  }
  ASSERT_GT(source_open, 0);
  std::printf("BIWI: cut at %.4f between the lips at %.4f / %.4f; they part %.4f for the source's %.4f (x scale %.3f)\n", cut,
              h_upper, h_lower, biwi_open, source_open, f.scale);
  EXPECT_GE(biwi_open, 0.5 * source_open * f.scale);
}

// BIWI.ply with the default landmarks of both templates (the BIWI template's set names its
// vertices): the joined lips are cut and open (a few strands remain: docs/RETARGET.md, Limits).
TEST(RetargetHeads, BundledHeadOntoBiwiScanWithLandmarks) {
  CT_REQUIRE_SHARED(path, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  const std::string dir = codetalker::test::source_dir() + "/models/landmarks";
  rt::FitOptions options;
  options.force = true;
  const auto biwi = rt::default_landmarks(dir, 23370);
  for (rt::Landmark l : rt::default_landmarks(dir, synth::make_face(synth::FaceShape{}).mesh.num_vertices())) {
    for (const auto& b : biwi)
      if (b.name == l.name) l.target_vertex = b.source_vertex;
    options.landmarks.push_back(l);
  }
  ASSERT_EQ(options.landmarks.size(), 10u);
  check_real_head(path, "", /*max_stretch=*/12.0, options);
}

TEST(RetargetHeads, BundledHeadOntoFacecapHead) {
  CT_REQUIRE_SHARED(path, "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb");
  check_real_head(path, "head", /*max_stretch=*/3.0);
}

bool exists(const std::string& p) {
  struct stat st;
  return stat(p.c_str(), &st) == 0;
}

// Runs the CLI, expects exit 1 with `file` and `what` in its message and `out` not written.
void expect_refused(const std::string& args, const std::string& file, const std::string& what, const std::string& out) {
  std::string output;
  const int rc = codetalker::test::run_command(codetalker::test::cli_path() + " -q retarget " + args, &output);
  EXPECT_EQ(rc, 1) << output;
  EXPECT_NE(output.find(file), std::string::npos) << output;
  EXPECT_NE(output.find(what), std::string::npos) << output;
  EXPECT_FALSE(exists(out)) << out;
}

TEST(RetargetCli, FitApplyAndBadInput) {
  if (codetalker::test::cli_path().empty()) GTEST_SKIP() << "CLI built without LibTorch";
  const std::string dir = codetalker::test::temp_dir("retarget_cli");
  const std::string src = codetalker::test::source_dir() + "/models/synth_face.ply";
  // A target: the bundled head itself, rotated a quarter turn and scaled to centimetres.
  codetalker::io::Mesh head = codetalker::io::read_mesh(src);
  for (size_t i = 0; i < head.vertices.size(); i += 3) {
    const float x = head.vertices[i], z = head.vertices[i + 2];
    head.vertices[i] = 100 * z, head.vertices[i + 1] *= 100, head.vertices[i + 2] = -100 * x;
  }
  codetalker::io::write_ply(dir + "/head_cm.ply", head);
  std::string output;
  ASSERT_EQ(codetalker::test::run_command(codetalker::test::cli_path() + " -q retarget fit --source " + src + " --target " +
                                              dir + "/head_cm.ply --out " + dir + "/head.fit",
                                          &output),
            0)
      << output;
  EXPECT_TRUE(exists(dir + "/head.fit.json"));
  EXPECT_TRUE(exists(dir + "/head.png"));
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const std::vector<float> anim = clip(face, 5);
  codetalker::io::write_npy(dir + "/anim.npy", codetalker::io::Array::from_floats(anim, {5, face.mesh.num_vertices() * 3}));
  ASSERT_EQ(codetalker::test::run_command(codetalker::test::cli_path() + " -q retarget apply --fit " + dir + "/head.fit --vertices " +
                                              dir + "/anim.npy --out " + dir + "/out.npy",
                                          &output),
            0)
      << output;
  const codetalker::io::Array out = codetalker::io::read_npy(dir + "/out.npy");
  ASSERT_EQ(out.shape, (std::vector<int64_t>{5, head.num_vertices() * 3}));

  // Landmarks (indices and a point) start the alignment and pull the registration.
  std::ofstream(dir + "/good_lm.json") << R"([{"name": "a", "source": 100, "target": 100}, {"name": "b", "source": 2000, "target": 2000},
    {"name": "c", "source": 3500, "target": 3500}, {"name": "d", "source": [0, 0, 0], "target": [0, 0, 0]}])";
  ASSERT_EQ(codetalker::test::run_command(codetalker::test::cli_path() + " -q retarget fit --no-png --source " + src + " --target " +
                                              dir + "/head_cm.ply --landmarks " + dir + "/good_lm.json --out " + dir + "/lm.fit",
                                          &output),
            0)
      << output;
  {
    std::ifstream in(dir + "/lm.fit.json");
    const nlohmann::json report = nlohmann::json::parse(in);
    EXPECT_LT(report["landmark_error_percent"].get<double>(), 0.5);
    EXPECT_GT(report["landmark_error_percent"].get<double>(), -1e-9);
    EXPECT_LT(report["face"]["mean_percent"].get<double>(), 0.5);
  }

  // Landmarks by name only: the sources from the bundled head's default set (models/landmarks).
  std::ofstream(dir + "/named_lm.json") << R"([{"name": "nose_tip", "target": 2073}, {"name": "mouth_right", "target": 1537},
    {"name": "mouth_left", "target": 1580}, {"name": "chin", "target": 1116}])";
  ASSERT_EQ(codetalker::test::run_command(codetalker::test::cli_path() + " retarget fit --no-png --source " + src + " --target " +
                                              dir + "/head_cm.ply --landmarks " + dir + "/named_lm.json --out " + dir + "/named.fit",
                                          &output),
            0)
      << output;
  EXPECT_NE(output.find("landmark error"), std::string::npos) << output;
  EXPECT_NE(output.find("mouth: open slit"), std::string::npos) << output;
  std::ofstream(dir + "/named_bad.json") << R"([{"name": "ear_lobe", "target": 1}, {"name": "chin", "target": 2}, {"name": "nose_tip", "target": 3}])";
  expect_refused("fit --source " + src + " --target " + dir + "/head_cm.ply --landmarks " + dir + "/named_bad.json --out " + dir +
                     "/h.fit",
                 "named_bad.json", "ear_lobe", dir + "/h.fit");

  // Bad input: exit 1, the file named, nothing written.
  std::ofstream(dir + "/nofaces.ply") << "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                         "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
  expect_refused("fit --source " + src + " --target " + dir + "/nofaces.ply --out " + dir + "/a.fit", "nofaces.ply", "", dir + "/a.fit");
  std::ofstream(dir + "/nan.obj") << "v 0 0 0\nv nan 0 0\nv 0 1 0\nv 1 1 1\nf 1 2 3\nf 2 3 4\n";
  expect_refused("fit --source " + src + " --target " + dir + "/nan.obj --out " + dir + "/b.fit", "nan.obj", "", dir + "/b.fit");
  std::ofstream(dir + "/huge.ply") << "ply\nformat binary_little_endian 1.0\nelement vertex 2000000000\nproperty float x\n"
                                      "property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  expect_refused("fit --source " + src + " --target " + dir + "/huge.ply --out " + dir + "/c.fit", "huge.ply", "", dir + "/c.fit");
  std::ofstream(dir + "/lm.json") << R"([{"name": "nose", "source": 0, "target": 99999999}, {"name": "a", "source": 1, "target": 1}, {"name": "b", "source": 2, "target": 2}])";
  expect_refused("fit --source " + src + " --target " + dir + "/head_cm.ply --landmarks " + dir + "/lm.json --out " + dir + "/d.fit",
                 "lm.json", "outside", dir + "/d.fit");
  std::ofstream(dir + "/lm2.json") << R"([{"name": "nose", "source": 0, "target": 1, "weight": 2}])";
  expect_refused("fit --source " + src + " --target " + dir + "/head_cm.ply --landmarks " + dir + "/lm2.json --out " + dir + "/e.fit",
                 "lm2.json", "unknown field", dir + "/e.fit");
  const std::vector<float> wrong(2 * 15069, 0.f);
  codetalker::io::write_npy(dir + "/flame_anim.npy", codetalker::io::Array::from_floats(wrong, {2, 15069}));
  expect_refused("apply --fit " + dir + "/head.fit --vertices " + dir + "/flame_anim.npy --out " + dir + "/f.npy", "flame_anim.npy",
                 "not of the fit's source mesh", dir + "/f.npy");
  {  // a FIT whose target was altered
    std::ifstream in(dir + "/head.fit");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const size_t at = text.find("\"target_rest\":[") + 15;
    text.insert(at, "1");
    std::ofstream(dir + "/altered.fit") << text;
  }
  expect_refused("apply --fit " + dir + "/altered.fit --vertices " + dir + "/anim.npy --out " + dir + "/g.npy", "altered.fit", "",
                 dir + "/g.npy");
}

}  // namespace

// FLAME_sample as DCC tools export it: in centimetres, z up (Blender, 3ds Max), or turned
// to face -z, moved off the origin. Turned back exactly, each fits as the upright head does
// (same similarity up to the turn, same mouth, the same face residual), and its mouth opens.
TEST(RetargetHeads, FlameSampleExportedZUpOrFacingBackFitsAsUpright) {
  CT_REQUIRE_SHARED(path, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  const codetalker::io::Mesh flame = codetalker::io::read_mesh(path);
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const rt::Fit upright = rt::fit(face.mesh, "synth_face", flame, path, "", {});
  const std::string dir = codetalker::test::temp_dir("retarget_turned");
  struct Turn { const char* name; double r[9]; };
  const Turn turns[] = {{"z_up", {1, 0, 0, 0, 0, -1, 0, 1, 0}}, {"facing_back", {-1, 0, 0, 0, 1, 0, 0, 0, -1}}};
  for (const Turn& turn : turns) {
    SCOPED_TRACE(turn.name);
    const std::string obj = dir + "/" + turn.name + ".obj";
    {
      std::ofstream out(obj);
      for (int64_t v = 0; v < flame.num_vertices(); ++v) {
        const float* p = &flame.vertices[static_cast<size_t>(3 * v)];
        double q[3];
        for (int r = 0; r < 3; ++r) q[r] = 100 * (turn.r[3 * r] * p[0] + turn.r[3 * r + 1] * p[1] + turn.r[3 * r + 2] * p[2]);
        out << "v " << q[0] + 3 << " " << q[1] - 5 << " " << q[2] + 2 << "\n";
      }
      for (size_t f = 0; f < flame.faces.size(); f += 3)
        out << "f " << flame.faces[f] + 1 << " " << flame.faces[f + 1] + 1 << " " << flame.faces[f + 2] + 1 << "\n";
    }
    const rt::Fit f = rt::fit(face.mesh, "synth_face", codetalker::io::read_mesh(obj), obj, "", {});
    EXPECT_NEAR(f.scale, 100 * upright.scale, 1e-3 * f.scale) << rt::describe(f.report);
    // The fit's rotation is the turn times the upright one.
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        double want = 0;
        for (int k = 0; k < 3; ++k) want += turn.r[3 * r + k] * upright.rotation[3 * k + c];
        EXPECT_NEAR(f.rotation[3 * r + c], want, 1e-3);
      }
    EXPECT_EQ(f.report.mouth.state, upright.report.mouth.state);
    EXPECT_NEAR(f.report.face.mean, upright.report.face.mean, 0.05) << rt::describe(f.report);
    EXPECT_NEAR(static_cast<double>(f.report.mouth.upper), static_cast<double>(upright.report.mouth.upper), 5);
    EXPECT_NEAR(static_cast<double>(f.report.mouth.lower), static_cast<double>(upright.report.mouth.lower), 5);
    check_real_head(obj, "");
  }
}

// facecap.glb's head mesh holds the lower teeth and the tongue as separate pieces inside the
// head, which the bundled head has no part for (its mouth cavity is elsewhere): they move as
// rigid bodies with the jaw, fitted to the chin, rather than staying still while the lips part.
TEST(RetargetHeads, FacecapsTeethAndTongueInsideTheHeadFollowTheJaw) {
  CT_REQUIRE_SHARED(path, "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb");
  const synth::Face face = synth::make_face(synth::FaceShape{});
  const codetalker::io::Scene scene = codetalker::io::read_scene(path);
  const auto& head = scene.meshes[codetalker::io::pick_scene_mesh(scene, "head")];
  const rt::Retarget r(rt::fit(face.mesh, "synth_face", head.as_mesh(), path, head.name, {}));
  const std::vector<int32_t>& inside = r.inside_vertices();
  EXPECT_EQ(inside.size(), 740u);  // 14 tooth pieces and the tongue
  EXPECT_EQ(r.jaw_following_vertices(), 740);
  const int frames = 24;
  const std::vector<float> src = clip(face, frames);
  const std::vector<float> out = r.apply(src.data(), frames, static_cast<int64_t>(face.mesh.vertices.size()));
  const rt::Fit& f = r.fit();
  const int64_t vt = r.target_vertices();
  const double up[3] = {f.rotation[1], f.rotation[4], f.rotation[7]};
  const auto at = [&](int t, int64_t j, int c) {
    return t < 0 ? f.target_rest[static_cast<size_t>(3 * j + c)] : out[static_cast<size_t>(t * 3 * vt + 3 * j + c)];
  };
  const auto drop = [&](int t, int64_t j) {
    double d = 0;
    for (int c = 0; c < 3; ++c) d -= up[c] * (at(t, j, c) - at(-1, j, c));
    return d;
  };
  // The frame the chin (the target's lowest vertex) drops most.
  int64_t chin = 0;
  for (int64_t j = 0; j < vt; ++j)
    if (-(up[0] * at(-1, j, 0) + up[1] * at(-1, j, 1) + up[2] * at(-1, j, 2)) >
        -(up[0] * at(-1, chin, 0) + up[1] * at(-1, chin, 1) + up[2] * at(-1, chin, 2)))
      chin = j;
  int open = 0;
  for (int t = 1; t < frames; ++t)
    if (drop(t, chin) > drop(open, chin)) open = t;
  ASSERT_GT(drop(open, chin), 0.005 * f.report.target_diagonal);
  double mean_drop = 0;
  for (int32_t j : inside) mean_drop += drop(open, j) / static_cast<double>(inside.size());
  EXPECT_GT(mean_drop, 0.5 * drop(open, chin));  // they go down with the jaw
  // ... as rigid bodies: distances between their vertices kept.
  double worst = 0;
  for (size_t i = 0; i + 7 < inside.size(); i += 7) {
    double rest = 0, now = 0;
    for (int c = 0; c < 3; ++c)
      rest += std::pow(at(-1, inside[i], c) - at(-1, inside[i + 7], c), 2),
          now += std::pow(at(open, inside[i], c) - at(open, inside[i + 7], c), 2);
    worst = std::max(worst, std::abs(std::sqrt(now) - std::sqrt(rest)));
  }
  EXPECT_LT(worst, 1e-4 * f.report.target_diagonal);
}

// FLAME_sample tilted 20 degrees about its facing axis (a scan taken with the head to one
// side): no axis-aligned turn undoes it, and ICP leaves about 10 degrees of the roll; its lip
// vertices then lay as near the bundled head's still mouth cavity as its lips, took the
// cavity, and tore open at the lower lip (the demo clip: edges stretched 16x; this clip: 80
// edge sides over 3x, 50 now). They take their lip's skin.
TEST(RetargetHeads, FlameSampleTiltedOpensItsMouthWithoutTearing) {
  CT_REQUIRE_SHARED(path, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  codetalker::io::Mesh flame = codetalker::io::read_mesh(path);
  const double c = std::cos(20 * M_PI / 180), s = std::sin(20 * M_PI / 180);
  for (size_t v = 0; v < flame.vertices.size(); v += 3) {
    const double x = flame.vertices[v], y = flame.vertices[v + 1];
    flame.vertices[v] = static_cast<float>(c * x - s * y), flame.vertices[v + 1] = static_cast<float>(s * x + c * y);
  }
  const std::string ply = codetalker::test::temp_dir("retarget_tilted") + "/tilted.ply";
  codetalker::io::write_ply(ply, flame);
  check_real_head(ply, "", /*max_stretch=*/10.0, {}, /*max_strands=*/60);
}
