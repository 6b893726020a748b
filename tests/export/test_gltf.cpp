// glTF 2.0 export: each .glb is parsed back here independently of the writer (header,
// JSON and BIN chunks, accessors, bounds) and every frame is rebuilt from the rest mesh,
// the morph targets and the animation's weights, then compared with the input.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "codetalker/export/gltf.h"
#include "codetalker/io/array.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "glb_parse.h"
#include "test_support.h"

using namespace codetalker;
using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

using test::expect_bounds;
using test::Glb;
using test::parse;

// Frame t rebuilt as base + Σ_k w[t,k] · target_k, in double from the file's floats.
// Returns the max vertex distance to `frames` over all frames, checking the structure on the way.
double reconstruction_error(const Glb& g, const std::vector<float>& frames, int64_t T, double fps) {
  const json& prim = g.doc["meshes"][0]["primitives"][0];
  const std::vector<float> base = g.floats(prim["attributes"]["POSITION"]);
  expect_bounds(g, prim["attributes"]["POSITION"]);
  const size_t N = base.size(), K = prim["targets"].size();
  std::vector<std::vector<float>> targets;
  for (const json& t : prim["targets"]) {
    targets.push_back(g.floats(t["POSITION"]));
    expect_bounds(g, t["POSITION"]);
    EXPECT_EQ(targets.back().size(), N);
  }
  EXPECT_EQ(g.doc["meshes"][0]["weights"].size(), K);
  const json& anim = g.doc["animations"][0];
  EXPECT_EQ(anim["channels"][0]["target"]["path"], "weights");
  EXPECT_EQ(anim["channels"][0]["target"]["node"], 0);
  const json& sampler = anim["samplers"][anim["channels"][0]["sampler"].get<size_t>()];
  const std::vector<float> times = g.floats(sampler["input"]);
  expect_bounds(g, sampler["input"]);
  EXPECT_EQ(int64_t(times.size()), T);
  for (int64_t t = 0; t < T; ++t) EXPECT_FLOAT_EQ(times[size_t(t)], float(t / fps)) << t;
  const std::vector<float> w = g.floats(sampler["output"]);
  EXPECT_EQ(w.size(), size_t(T) * K);
  double worst = 0;
  for (int64_t t = 0; t < T; ++t)
    for (size_t v = 0; v < N; v += 3) {
      double d2 = 0;
      for (size_t c = 0; c < 3; ++c) {
        double x = base[v + c];
        for (size_t k = 0; k < K; ++k) x += double(w[size_t(t) * K + k]) * targets[k][v + c];
        const double e = x - frames[size_t(t) * N + v + c];
        d2 += e * e;
      }
      worst = std::max(worst, std::sqrt(d2));
    }
  return worst;
}

io::Mesh face() { return io::read_mesh(test::source_dir() + "/models/synth_face.ply"); }

// `modes` spatial patterns (jaw drop, lip stretch, brow raise, …) with independent
// temporal curves: an animation of rank `modes` around the face.
std::vector<float> animate(const io::Mesh& m, int64_t T, int modes, float amplitude, float noise = 0) {
  const size_t N = m.vertices.size();
  std::vector<float> out(size_t(T) * N);
  uint32_t rng = 12345;
  for (int64_t t = 0; t < T; ++t)
    for (size_t i = 0; i < N; i += 3) {
      const float x = m.vertices[i], y = m.vertices[i + 1];
      float d[3] = {0, 0, 0};
      for (int k = 0; k < modes; ++k) {
        const float a = amplitude * std::sin(0.3f * float(t) * float(k + 1) + float(k));
        d[k % 3] += a * std::cos(float(k + 1) * 7.0f * x + float(k) * 3.0f * y);
      }
      for (size_t c = 0; c < 3; ++c) {
        rng = rng * 1664525u + 1013904223u;
        const float r = noise * (float(rng >> 8) / float(1u << 24) - 0.5f);
        out[size_t(t) * N + i + c] = m.vertices[i + c] + d[c] + r;
      }
    }
  return out;
}

exporter::GlbInput input(const io::Mesh& m, const std::vector<float>& frames) {
  exporter::GlbInput in;
  in.base = m.vertices;
  in.faces = m.faces;
  in.frames = frames.data();
  in.num_frames = int64_t(frames.size() / m.vertices.size());
  in.fps = 30;
  in.frames_name = "anim.npy";
  in.mesh_name = "face.ply";
  return in;
}

std::string error_of(const exporter::GlbInput& in) {
  try {
    exporter::glb_bytes(in);
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Gltf, PcaFindsTheRankAndMeetsTheTolerance) {
  const io::Mesh m = face();
  const int64_t T = 60;
  const std::vector<float> frames = animate(m, T, 3, 0.01f);
  exporter::GlbInput in = input(m, frames);
  exporter::GlbStats s;
  const Glb g = parse(exporter::glb_bytes(in, &s));
  EXPECT_EQ(s.frames, T);
  EXPECT_EQ(s.vertices, m.num_vertices());
  EXPECT_EQ(s.triangles, m.num_faces());
  EXPECT_FALSE(s.one_per_frame);
  // Three independent motion patterns: two components cannot reconstruct them, three can.
  EXPECT_EQ(s.targets, 3);
  EXPECT_LE(s.max_error_relative(), 1e-4);
  const double err = reconstruction_error(g, frames, T, 30);
  EXPECT_LE(err, 1e-4 * s.face_size);
  EXPECT_NEAR(err, s.max_error, 1e-6 * s.face_size);  // the stated error is the file's
  // PCA weights are scaled into [-1, 1], the largest of each target +1.
  const json& sampler = g.doc["animations"][0]["samplers"][0];
  const std::vector<float> w = g.floats(sampler["output"]);
  for (int64_t k = 0; k < s.targets; ++k) {
    float peak = -2;
    for (int64_t t = 0; t < T; ++t) {
      EXPECT_LE(std::abs(w[size_t(t * s.targets + k)]), 1.0f + 1e-6f);
      peak = std::max(peak, w[size_t(t * s.targets + k)]);
    }
    EXPECT_FLOAT_EQ(peak, 1.0f) << "target " << k;
  }
  EXPECT_EQ(sampler["interpolation"], "LINEAR");
  EXPECT_EQ(g.doc["extras"]["fps"], 30.0);
  EXPECT_EQ(g.doc["extras"]["frames"], T);
  EXPECT_EQ(g.doc["extras"]["morph"], "pca");
  EXPECT_FALSE(g.doc["extras"].contains("audio"));
  EXPECT_EQ(g.doc["scenes"][0]["extras"], g.doc["extras"]);
  // The face: positions are the rest mesh, normals unit length, the triangles as given.
  const json& prim = g.doc["meshes"][0]["primitives"][0];
  EXPECT_EQ(g.floats(prim["attributes"]["POSITION"]), m.vertices);
  const std::vector<float> n = g.floats(prim["attributes"]["NORMAL"]);
  ASSERT_EQ(n.size(), m.vertices.size());
  for (size_t i = 0; i < n.size(); i += 3)
    EXPECT_NEAR(std::sqrt(n[i] * n[i] + n[i + 1] * n[i + 1] + n[i + 2] * n[i + 2]), 1.0, 1e-5);
  const std::vector<uint32_t> idx = g.indices(prim["indices"]);
  EXPECT_EQ(g.doc["accessors"][prim["indices"].get<size_t>()]["componentType"], 5123);  // uint16 fits
  ASSERT_EQ(idx.size(), m.faces.size());
  for (size_t i = 0; i < idx.size(); ++i) EXPECT_EQ(int64_t(idx[i]), int64_t(m.faces[i]));
  // Deterministic: the same input gives the same bytes.
  EXPECT_EQ(exporter::glb_bytes(in), exporter::glb_bytes(in));
}

TEST(Gltf, NoisyMotionNeedsMoreTargetsAndATighterToleranceMore) {
  const io::Mesh m = face();
  const int64_t T = 40;
  const std::vector<float> frames = animate(m, T, 5, 0.01f, 2e-4f);
  exporter::GlbInput in = input(m, frames);
  exporter::GlbStats loose, tight;
  in.tolerance = 1e-2;
  const Glb gl = parse(exporter::glb_bytes(in, &loose));
  in.tolerance = 1e-4;
  const Glb gt = parse(exporter::glb_bytes(in, &tight));
  EXPECT_LT(loose.targets, tight.targets);
  EXPECT_LE(reconstruction_error(gl, frames, T, 30), 1e-2 * loose.face_size);
  EXPECT_LE(reconstruction_error(gt, frames, T, 30), 1e-4 * tight.face_size);
  // Minimal: with one target fewer, the error is over the tolerance.
  in.basis = tight.targets - 1;
  exporter::GlbStats fewer;
  const Glb gf = parse(exporter::glb_bytes(in, &fewer));
  EXPECT_EQ(fewer.targets, tight.targets - 1);
  const double err = reconstruction_error(gf, frames, T, 30);
  EXPECT_GT(err, 1e-4 * tight.face_size);
  EXPECT_NEAR(err, fewer.max_error, 1e-6 * fewer.face_size);
}

TEST(Gltf, ExplicitBasisIsCappedAtTheFrameCount) {
  const io::Mesh m = face();
  const std::vector<float> frames = animate(m, 6, 4, 0.01f, 1e-3f);
  exporter::GlbInput in = input(m, frames);
  in.basis = 50;
  exporter::GlbStats s;
  const Glb g = parse(exporter::glb_bytes(in, &s));
  EXPECT_EQ(s.targets, 6);
  EXPECT_LE(reconstruction_error(g, frames, 6, 30), 1e-6 * s.face_size);  // a complete basis
}

TEST(Gltf, OneTargetPerFrameIsExact) {
  const io::Mesh m = face();
  const int64_t T = 12;
  const std::vector<float> frames = animate(m, T, 4, 0.02f, 1e-3f);
  exporter::GlbInput in = input(m, frames);
  in.basis = 0;
  in.fps = 25;
  in.interpolation = exporter::Interpolation::Step;
  exporter::GlbStats s;
  const Glb g = parse(exporter::glb_bytes(in, &s));
  EXPECT_TRUE(s.one_per_frame);
  EXPECT_EQ(s.targets, T);
  const json& prim = g.doc["meshes"][0]["primitives"][0];
  ASSERT_EQ(int64_t(prim["targets"].size()), T);
  // Target t is frame t minus the rest face, its weights one-hot.
  const std::vector<float> w = g.floats(g.doc["animations"][0]["samplers"][0]["output"]);
  for (int64_t t = 0; t < T; ++t)
    for (int64_t k = 0; k < T; ++k) EXPECT_EQ(w[size_t(t * T + k)], t == k ? 1.0f : 0.0f);
  for (int64_t t = 0; t < T; t += 5) {
    const std::vector<float> d = g.floats(prim["targets"][size_t(t)]["POSITION"]);
    for (size_t j = 0; j < d.size(); ++j) EXPECT_EQ(d[j], frames[size_t(t) * d.size() + j] - m.vertices[j]);
  }
  // base + (x - base) in float: x up to the rounding of one subtraction.
  const double err = reconstruction_error(g, frames, T, 25);
  EXPECT_LE(err, 1e-7 * s.face_size);
  EXPECT_NEAR(err, s.max_error, 1e-12);
  EXPECT_EQ(g.doc["animations"][0]["samplers"][0]["interpolation"], "STEP");
  EXPECT_EQ(g.doc["extras"]["morph"], "frames");
  EXPECT_EQ(g.doc["extras"]["fps"], 25.0);
}

TEST(Gltf, StillFaceAndSingleFrame) {
  const io::Mesh m = face();
  std::vector<float> still = m.vertices;
  still.insert(still.end(), m.vertices.begin(), m.vertices.end());
  exporter::GlbStats s;
  const Glb g = parse(exporter::glb_bytes(input(m, still), &s));
  EXPECT_EQ(s.targets, 1);  // glTF needs a target for the weights channel
  EXPECT_EQ(s.max_error, 0.0);
  EXPECT_EQ(reconstruction_error(g, still, 2, 30), 0.0);
  const std::vector<float> one = animate(m, 1, 2, 0.01f);
  const Glb g1 = parse(exporter::glb_bytes(input(m, one), &s));
  EXPECT_EQ(s.frames, 1);
  EXPECT_LE(reconstruction_error(g1, one, 1, 30), 1e-4 * s.face_size);
}

TEST(Gltf, LargeMeshesUse32BitIndices) {
  io::Mesh grid;  // 300 × 240 vertices: more than uint16 indices can address
  const int W = 300, H = 240;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) grid.vertices.insert(grid.vertices.end(), {x * 0.01f, y * 0.01f, 0.0f});
  for (int y = 0; y + 1 < H; ++y)
    for (int x = 0; x + 1 < W; ++x) {
      const int a = y * W + x;
      grid.faces.insert(grid.faces.end(), {a, a + 1, a + W, a + 1, a + W + 1, a + W});
    }
  std::vector<float> frames = grid.vertices;
  frames.insert(frames.end(), grid.vertices.begin(), grid.vertices.end());
  for (size_t i = grid.vertices.size() + 2; i < frames.size(); i += 3) frames[i] = 0.05f * frames[i - 1];
  exporter::GlbStats s;
  const Glb g = parse(exporter::glb_bytes(input(grid, frames), &s));
  const json& prim = g.doc["meshes"][0]["primitives"][0];
  EXPECT_EQ(g.doc["accessors"][prim["indices"].get<size_t>()]["componentType"], 5125);
  const std::vector<uint32_t> idx = g.indices(prim["indices"]);
  ASSERT_EQ(idx.size(), grid.faces.size());
  EXPECT_EQ(idx.back(), uint32_t(grid.faces.back()));
  EXPECT_LE(reconstruction_error(g, frames, 2, 30), 1e-4 * s.face_size);
}

TEST(Gltf, BadInputNamesTheFile) {
  const io::Mesh m = face();
  const std::vector<float> frames = animate(m, 4, 2, 0.01f);
  auto expect = [&](const exporter::GlbInput& in, const std::string& a, const std::string& b) {
    const std::string e = error_of(in);
    EXPECT_NE(e.find(a), std::string::npos) << e;
    EXPECT_NE(e.find(b), std::string::npos) << e;
  };
  exporter::GlbInput in = input(m, frames);
  in.frame_floats = m.vertices.size() + 3;
  expect(in, "anim.npy", "vertices");
  in = input(m, frames);
  in.num_frames = 0;
  expect(in, "anim.npy", "no frames");
  std::vector<float> nan = frames;
  nan[m.vertices.size() * 2 + 7] = NAN;
  in = input(m, nan);
  expect(in, "anim.npy", "frame 2 contains NaN");
  in = input(m, frames);
  in.faces[5] = int32_t(m.num_vertices());
  const std::string nv = std::to_string(m.num_vertices());
  expect(in, "face.ply", "face #1 uses vertex " + nv + ", out of range for " + nv + " vertices");
  in.faces[5] = -1;
  expect(in, "face.ply", "out of range");
  in = input(m, frames);
  in.faces.clear();
  expect(in, "face.ply", "no faces");
  in = input(m, frames);
  in.base.pop_back();
  expect(in, "face.ply", "not V*3");
  in = input(m, frames);
  in.basis = -2;
  expect(in, "basis", "-2");
  in = input(m, frames);
  in.fps = 0;
  expect(in, "fps", "positive");
  EXPECT_THROW(exporter::parse_interpolation("cubic"), Error);

  // write_glb leaves nothing behind on bad input.
  const std::string d = test::temp_dir("gltf_bad");
  in = input(m, nan);
  EXPECT_THROW(exporter::write_glb(in, d + "/a.glb"), FormatError);
  io::write_file_atomic(d + "/speech.wav", "RIFF", 4);
  EXPECT_THROW(exporter::write_glb(in, d + "/b.glb", d + "/speech.wav"), FormatError);
  EXPECT_THROW(exporter::write_glb(input(m, frames), d + "/c.glb", d + "/missing.wav"), FormatError);
  std::vector<std::string> left;
  for (const auto& e : fs::directory_iterator(d)) left.push_back(e.path().filename().string());
  EXPECT_EQ(left, std::vector<std::string>{"speech.wav"});
}

TEST(Gltf, WritesAtomicallyAndCopiesTheAudioBeside) {
  const io::Mesh m = face();
  const std::vector<float> frames = animate(m, 10, 2, 0.01f);
  const std::string d = test::temp_dir("gltf_audio");
  const std::string audio = "RIFF....WAVEfmt not really audio, copied byte for byte";
  io::write_file_atomic(d + "/speech.wav", audio.data(), audio.size());
  const exporter::GlbStats s = exporter::write_glb(input(m, frames), d + "/anim.glb", d + "/speech.wav");
  EXPECT_EQ(exporter::audio_path_beside(d + "/anim.glb", d + "/speech.wav"), d + "/anim.wav");
  const std::vector<uint8_t> copied = io::read_file(d + "/anim.wav");
  EXPECT_EQ(std::string(copied.begin(), copied.end()), audio);
  const std::vector<uint8_t> bytes = io::read_file(d + "/anim.glb");
  EXPECT_EQ(bytes.size(), s.bytes);
  const Glb g = parse(std::string(bytes.begin(), bytes.end()));
  EXPECT_EQ(g.doc["extras"]["audio"], "anim.wav");
  EXPECT_EQ(g.doc["scenes"][0]["extras"]["audio"], "anim.wav");
  // The audio already beside the .glb under its name: referenced, not copied onto itself.
  exporter::write_glb(input(m, frames), d + "/anim.glb", d + "/anim.wav");
  EXPECT_EQ(io::read_file(d + "/anim.wav"), copied);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(d)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"anim.glb", "anim.wav", "speech.wav"}));  // no temporaries
  EXPECT_NE(exporter::describe(s, "anim.glb").find("PCA morph targets"), std::string::npos);
}

// ---- the CLI ----

namespace {

std::string cli() { return test::cli_path(); }
std::string face_path() { return test::source_dir() + "/models/synth_face.ply"; }

std::string write_npy(const std::string& path, const std::vector<float>& v, std::vector<int64_t> shape) {
  io::write_npy(path, io::Array::from_floats(v, shape));
  return path;
}

}  // namespace

TEST(CliExport, WritesAGlbAndStatesTargetsAndError) {
  const io::Mesh m = face();
  const std::string d = test::temp_dir("cli_export");
  const std::vector<float> frames = animate(m, 20, 3, 0.01f);
  const std::string npy = write_npy(d + "/anim.npy", frames, {20, int64_t(m.vertices.size())});
  io::write_wav(d + "/speech.wav", std::vector<float>(16000 * 2 / 3, 0.0f), 16000);  // 20 frames' worth
  std::string out;
  ASSERT_EQ(test::run_command(cli() + " export --vertices " + npy + " --mesh " + face_path() + " --wav " + d +
                                  "/speech.wav --out " + d + "/out/anim.glb",
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("3 PCA morph targets"), std::string::npos) << out;
  EXPECT_NE(out.find("max vertex error"), std::string::npos) << out;
  const std::vector<uint8_t> bytes = io::read_file(d + "/out/anim.glb");
  const Glb g = parse(std::string(bytes.begin(), bytes.end()));
  EXPECT_EQ(g.doc["extras"]["audio"], "anim.wav");
  EXPECT_EQ(g.doc["extras"]["fps"], 30.0);  // neither FLAME nor BIWI: VOCASET's 30
  EXPECT_TRUE(fs::exists(d + "/out/anim.wav"));
  EXPECT_LE(reconstruction_error(g, frames, 20, 30), 1e-4 * g.doc["extras"]["face_size"].get<double>());

  ASSERT_EQ(test::run_command(cli() + " export -q --basis 0 --fps 25 --interpolation step --vertices " + npy +
                                  " --mesh " + face_path() + " --out " + d + "/frames.glb",
                              &out),
            0)
      << out;
  EXPECT_EQ(out, "");
  const std::vector<uint8_t> fb = io::read_file(d + "/frames.glb");
  const Glb f = parse(std::string(fb.begin(), fb.end()));
  EXPECT_EQ(f.doc["meshes"][0]["primitives"][0]["targets"].size(), 20u);
  EXPECT_EQ(f.doc["extras"]["fps"], 25.0);
  EXPECT_LE(reconstruction_error(f, frames, 20, 25), 1e-7 * f.doc["extras"]["face_size"].get<double>());
}

TEST(CliExport, BadInputFailsNamingTheFileAndWritesNothing) {
  const io::Mesh m = face();
  const std::string d = test::temp_dir("cli_export_bad");
  const std::string base = cli() + " export --mesh " + face_path() + " --out " + d + "/x.glb --vertices ";
  std::string out;
  // Vertex count mismatch.
  const std::vector<float> small(3 * 30, 0.0f);
  const std::string wrong = write_npy(d + "/wrong.npy", small, {3, 30});
  EXPECT_NE(test::run_command(base + wrong, &out), 0);
  EXPECT_NE(out.find("wrong.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("10-vertex mesh"), std::string::npos) << out;
  // NaN.
  std::vector<float> frames = animate(m, 3, 1, 0.01f);
  frames[5] = NAN;
  const std::string nan = write_npy(d + "/nan.npy", frames, {3, int64_t(m.vertices.size())});
  EXPECT_NE(test::run_command(base + nan, &out), 0);
  EXPECT_NE(out.find("nan.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("NaN"), std::string::npos) << out;
  // Empty clip.
  const std::string empty = write_npy(d + "/empty.npy", {}, {0, int64_t(m.vertices.size())});
  EXPECT_NE(test::run_command(base + empty, &out), 0);
  EXPECT_NE(out.find("empty.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("no frames"), std::string::npos) << out;
  // Faces out of range: a PLY whose triangle names vertex 7 of 3 (the library's own check is
  // Gltf.BadInputNamesTheFile's: a server's faces do not come through the readers).
  {
    std::ofstream ply(d + "/bad.ply");
    ply << "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
           "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
  }
  const std::string tri = write_npy(d + "/tri.npy", std::vector<float>(9, 0.5f), {1, 9});
  EXPECT_NE(test::run_command(cli() + " export --mesh " + d + "/bad.ply --vertices " + tri + " --out " + d + "/x.glb",
                              &out),
            0);
  EXPECT_NE(out.find("bad.ply"), std::string::npos) << out;
  EXPECT_NE(out.find("uses vertex 7"), std::string::npos) << out;  // the PLY reader checks it
  // Audio that is not audio.
  io::write_file_atomic(d + "/speech.wav", "not audio", 9);
  const std::string good = write_npy(d + "/good.npy", animate(m, 3, 1, 0.01f), {3, int64_t(m.vertices.size())});
  EXPECT_NE(test::run_command(base + good + " --wav " + d + "/speech.wav", &out), 0);
  EXPECT_NE(out.find("speech.wav"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(d + "/x.glb"));
  EXPECT_FALSE(fs::exists(d + "/x.wav"));
}

TEST(CliExport, PredictWritesAGlbOfItsFramesWithTheSpeech) {
  const std::string root = test::source_dir(), d = test::temp_dir("cli_predict_glb");
  std::vector<float> tone(16000, 0.0f);  // 1 s: any sound animates
  for (size_t i = 0; i < tone.size(); ++i) tone[i] = 0.3f * std::sin(0.05f * float(i)) * std::sin(0.0007f * float(i));
  io::write_wav(d + "/speech.wav", tone, 16000);
  std::string out;
  ASSERT_EQ(test::run_command(cli() + " predict -q --config " + root + "/config/synth/stage2.yaml --checkpoint " + root +
                                  "/models/synth_stage2.pth.tar --vqvae " + root + "/models/synth_stage1.pth.tar" +
                                  " --wav2vec2 " + root + "/config/synth/wav2vec2 --wav " + d + "/speech.wav" +
                                  " --template " + face_path() + " --condition SynthFace_01 --out " + d +
                                  "/anim.npy --glb " + d + "/anim.glb",
                              &out),
            0)
      << out;
  const io::Array a = io::read_npy(d + "/anim.npy");
  const std::vector<float> frames = a.to_floats();
  const std::vector<uint8_t> bytes = io::read_file(d + "/anim.glb");
  const Glb g = parse(std::string(bytes.begin(), bytes.end()));
  EXPECT_EQ(g.doc["extras"]["frames"], a.shape[0]);
  EXPECT_EQ(g.doc["extras"]["audio"], "anim.wav");
  EXPECT_EQ(io::read_file(d + "/anim.wav"), io::read_file(d + "/speech.wav"));
  const double fps = g.doc["extras"]["fps"].get<double>();
  EXPECT_EQ(fps, 30.0);
  EXPECT_LE(reconstruction_error(g, frames, a.shape[0], fps), 1e-4 * g.doc["extras"]["face_size"].get<double>());
  // The rest pose is the template.
  EXPECT_EQ(g.floats(g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]), face().vertices);
}
