// The scene writer (export/gltf_scene.h) and what writes through it: meshes animated by
// frames (PCA) or by given morph targets and weights, still meshes, one channel per animated
// mesh; every animated mesh rebuilt from the file and compared with its input. The CLI's
// `retarget apply --out X.glb` on facecap.glb: the whole scene, head animated, eyes and (upper)
// teeth still, the speech beside it; bad input writes nothing.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>

#include "codetalker/export/character.h"
#include "codetalker/export/gltf_scene.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/render/png.h"
#include "codetalker/retarget.h"
#include "glb_parse.h"
#include "test_support.h"

using namespace codetalker;
using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

using test::expect_bounds;
using test::Glb;
using test::parse;

constexpr const char* kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";

// The channel driving node `node`'s weights, or nullptr.
const json* channel_of(const Glb& g, size_t node) {
  if (!g.doc.contains("animations")) return nullptr;
  for (const json& c : g.doc["animations"][0]["channels"])
    if (c["target"]["node"] == node && c["target"]["path"] == "weights") return &c;
  return nullptr;
}

// Every frame of mesh `m` rebuilt from the file (base + Σ w · target); the max vertex distance
// to `frames` (T × V*3). A still mesh is its base in every frame.
double rebuilt_error(const Glb& g, size_t m, const std::vector<float>& frames, int64_t T) {
  const json& prim = g.doc["meshes"][m]["primitives"][0];
  const std::vector<float> base = g.floats(prim["attributes"]["POSITION"]);
  expect_bounds(g, prim["attributes"]["POSITION"]);
  const size_t N = base.size();
  std::vector<std::vector<float>> targets;
  if (prim.contains("targets"))
    for (const json& t : prim["targets"]) {
      targets.push_back(g.floats(t["POSITION"]));
      expect_bounds(g, t["POSITION"]);
    }
  const size_t K = targets.size();
  std::vector<float> w(size_t(T) * K, 0.0f);
  if (const json* c = channel_of(g, m)) {
    const json& sampler = g.doc["animations"][0]["samplers"][(*c)["sampler"].get<size_t>()];
    w = g.floats(sampler["output"]);
    EXPECT_EQ(w.size(), size_t(T) * K);
    EXPECT_EQ(g.floats(sampler["input"]).size(), size_t(T));
  }
  double worst = 0;
  for (int64_t t = 0; t < T; ++t)
    for (size_t v = 0; v < N; v += 3) {
      double d2 = 0;
      for (size_t c = 0; c < 3; ++c) {
        double x = base[v + c];
        for (size_t k = 0; k < K; ++k) x += double(w[size_t(t) * K + k]) * targets[k][v + c];
        d2 += std::pow(x - frames[size_t(t) * N + v + c], 2);
      }
      worst = std::max(worst, std::sqrt(d2));
    }
  return worst;
}

io::Mesh face() { return io::read_mesh(test::source_dir() + "/models/synth_face.ply"); }

// A three-mesh scene: the face with a jaw-like motion, a small "teeth" copy moving rigidly
// down and back, an "eye" copy that stays.
struct ThreeMeshes {
  io::Mesh face = ::face();
  int64_t T = 12;
  std::vector<float> face_frames, teeth_base, teeth_frames, eye_base, eye_frames;
  ThreeMeshes() {
    const size_t N = face.vertices.size();
    for (size_t i = 0; i < N; ++i) {
      teeth_base.push_back(0.2f * face.vertices[i] + (i % 3 == 1 ? -0.05f : 0.0f));
      eye_base.push_back(0.1f * face.vertices[i] + (i % 3 == 1 ? 0.05f : 0.0f));
    }
    for (int64_t t = 0; t < T; ++t) {
      const float a = 0.01f * std::sin(0.5f * float(t));
      for (size_t i = 0; i < N; i += 3) {
        const float y = face.vertices[i + 1];
        face_frames.insert(face_frames.end(), {face.vertices[i], face.vertices[i + 1] + (y < 0 ? a * y * 10 : 0.0f), face.vertices[i + 2]});
        teeth_frames.insert(teeth_frames.end(), {teeth_base[i], teeth_base[i + 1] - a, teeth_base[i + 2] - 0.5f * a});
      }
      eye_frames.insert(eye_frames.end(), eye_base.begin(), eye_base.end());
    }
  }
  exporter::SceneGlbInput input() const {
    exporter::SceneGlbInput in;
    in.num_frames = T;
    in.fps = 25;
    for (const char* name : {"face", "teeth", "eye"}) {
      exporter::SceneMeshInput m;
      m.name = name;
      m.faces = face.faces;
      in.meshes.push_back(m);
    }
    in.meshes[0].base = face.vertices, in.meshes[0].frames = face_frames.data();
    in.meshes[1].base = teeth_base, in.meshes[1].frames = teeth_frames.data();
    in.meshes[2].base = eye_base, in.meshes[2].frame_data = eye_frames;
    return in;
  }
};

TEST(GltfScene, MeshesMovingByFramesAreRebuiltAndAStillOneHasNoTargets) {
  const ThreeMeshes s;
  exporter::SceneGlbStats stats;
  const Glb g = parse(exporter::scene_glb_bytes(s.input(), &stats));
  ASSERT_EQ(g.doc["nodes"].size(), 3u);
  ASSERT_EQ(g.doc["scenes"][0]["nodes"].size(), 3u);
  ASSERT_EQ(stats.meshes.size(), 3u);
  EXPECT_TRUE(stats.meshes[0].animated);
  EXPECT_TRUE(stats.meshes[1].animated);
  EXPECT_FALSE(stats.meshes[2].animated);
  EXPECT_FALSE(g.doc["meshes"][2]["primitives"][0].contains("targets"));
  EXPECT_EQ(g.doc["animations"][0]["channels"].size(), 2u);
  EXPECT_EQ(g.doc["animations"][0]["samplers"][0]["input"], g.doc["animations"][0]["samplers"][1]["input"]);
  EXPECT_EQ(g.doc["extras"]["fps"], 25.0);
  EXPECT_EQ(g.doc["extras"]["morph"], "pca");
  EXPECT_EQ(g.doc["materials"].size(), 3u);
  const double tol = 1e-4 * stats.face_size * 1.0001;
  EXPECT_LE(rebuilt_error(g, 0, s.face_frames, s.T), tol);
  EXPECT_LE(rebuilt_error(g, 1, s.teeth_frames, s.T), tol);
  EXPECT_EQ(rebuilt_error(g, 2, s.eye_frames, s.T), 0.0);
  EXPECT_NE(exporter::describe(stats, "x.glb").find("3 meshes (2 animated)"), std::string::npos);
}

std::string base64(const std::vector<uint8_t>& b) {
  static const char* abc = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < b.size(); i += 3) {
    const size_t n_bytes = std::min<size_t>(3, b.size() - i);
    uint32_t n = uint32_t(b[i]) << 16;
    if (n_bytes > 1) n |= uint32_t(b[i + 1]) << 8;
    if (n_bytes > 2) n |= b[i + 2];
    for (size_t k = 0; k < 4; ++k) out.push_back(k <= n_bytes ? abc[(n >> (18 - 6 * k)) & 63] : '=');
  }
  return out;
}

// A character's own materials survive the round trip: the writer embeds the textured one's
// PNG with its KHR_texture_transform and sampler, TEXCOORD_0 and the untextured factors; the
// reader gets the same back from the .glb, and from a .gltf whose image is a file beside it
// or a data URI.
TEST(GltfScene, TheCharactersMaterialsTexturesAndTexcoordsRoundTrip) {
  const ThreeMeshes s;
  const std::string dir = test::temp_dir("scene_materials");
  render::Image tex;
  tex.width = 4, tex.height = 2;
  tex.rgb.resize(4 * 2 * 3);
  for (size_t i = 0; i < tex.rgb.size(); ++i) tex.rgb[i] = static_cast<uint8_t>(37 * i);
  render::write_png(dir + "/skin.png", tex);
  const std::vector<uint8_t> png = io::read_file(dir + "/skin.png");
  exporter::SceneGlbInput in = s.input();
  io::SceneMaterial skin;
  skin.name = "skin";
  skin.base_color = {0.9f, 0.8f, 0.7f, 1.0f};
  skin.metallic = 0, skin.roughness = 0.4f, skin.double_sided = true;
  skin.image = 0, skin.mag_filter = 9729, skin.wrap_s = 33071;
  skin.uv_transform = true, skin.uv_offset = {0.25f, 0.5f}, skin.uv_scale = {0.001f, 0.002f};
  io::SceneMaterial enamel;
  enamel.name = "enamel", enamel.base_color = {1, 1, 0.9f, 0.5f}, enamel.alpha_mode = "BLEND", enamel.emissive = {0.1f, 0, 0};
  in.materials = {skin, enamel};
  in.images = {{"image/png", png}};
  const size_t V = in.meshes[0].base.size() / 3;
  for (size_t v = 0; v < V; ++v) in.meshes[0].texcoords.insert(in.meshes[0].texcoords.end(), {float(v % 97), float(v / 97)});
  in.meshes[0].material = 0, in.meshes[1].material = 1;  // the eye keeps its colour
  const std::string bytes = exporter::scene_glb_bytes(in);
  const Glb g = parse(bytes);
  EXPECT_EQ(g.doc["extensionsUsed"], json::array({"KHR_texture_transform"}));
  ASSERT_EQ(g.doc["materials"].size(), 3u);  // the two given, then the eye's colour

  auto check = [&](const io::Scene& r, const std::string& where) {
    SCOPED_TRACE(where);
    ASSERT_EQ(r.meshes.size(), 3u);
    ASSERT_EQ(r.materials.size(), 3u);
    ASSERT_EQ(r.images.size(), 1u);
    EXPECT_EQ(r.images[0].mime_type, "image/png");
    EXPECT_EQ(r.images[0].bytes, png);
    const io::SceneMaterial& a = r.materials[size_t(r.meshes[0].material)];
    EXPECT_EQ(a.name, "skin");
    EXPECT_EQ(a.image, 0);
    EXPECT_FLOAT_EQ(a.base_color[1], 0.8f);
    EXPECT_FLOAT_EQ(a.roughness, 0.4f);
    EXPECT_TRUE(a.double_sided);
    EXPECT_EQ(a.mag_filter, 9729);
    EXPECT_EQ(a.wrap_s, 33071);
    EXPECT_EQ(a.wrap_t, 10497);
    EXPECT_TRUE(a.uv_transform);
    EXPECT_FLOAT_EQ(a.uv_scale[1], 0.002f);
    EXPECT_FLOAT_EQ(a.uv_offset[0], 0.25f);
    EXPECT_EQ(r.meshes[0].texcoords, in.meshes[0].texcoords);
    const io::SceneMaterial& b = r.materials[size_t(r.meshes[1].material)];
    EXPECT_EQ(b.name, "enamel");
    EXPECT_EQ(b.alpha_mode, "BLEND");
    EXPECT_FLOAT_EQ(b.base_color[3], 0.5f);
    EXPECT_FLOAT_EQ(b.emissive[0], 0.1f);
    EXPECT_EQ(b.image, -1);
    EXPECT_TRUE(r.meshes[1].texcoords.empty());
    EXPECT_EQ(r.materials[size_t(r.meshes[2].material)].name, "eye");
  };
  check(io::read_gltf_bytes(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "m.glb"), "glb");

  // The same as .gltf + .bin, the image a file beside it, then a data URI.
  json doc = g.doc;
  const size_t json_len = *reinterpret_cast<const uint32_t*>(bytes.data() + 12);
  const size_t bin_at = 20 + json_len + 8;
  io::write_file_atomic(dir + "/m.bin", bytes.data() + bin_at, bytes.size() - bin_at);
  doc["buffers"][0]["uri"] = "m.bin";
  doc["images"][0] = {{"uri", "skin.png"}};
  io::write_file_atomic(dir + "/m.gltf", doc.dump().data(), doc.dump().size());
  check(io::read_scene(dir + "/m.gltf"), "gltf, image beside it");
  doc["images"][0] = {{"uri", "data:image/png;base64," + base64(png)}};
  io::write_file_atomic(dir + "/d.gltf", doc.dump().data(), doc.dump().size());
  check(io::read_scene(dir + "/d.gltf"), "gltf, data URI");
  // An image that cannot be had drops the texture, not the mesh.
  doc["images"][0] = {{"uri", "missing.png"}};
  io::write_file_atomic(dir + "/x.gltf", doc.dump().data(), doc.dump().size());
  const io::Scene x = io::read_scene(dir + "/x.gltf");
  ASSERT_EQ(x.meshes.size(), 3u);
  EXPECT_TRUE(x.images.empty());
  EXPECT_EQ(x.materials[size_t(x.meshes[0].material)].image, -1);
  // A textured material on a mesh without texture coordinates is refused by the writer.
  in.meshes[0].texcoords.clear();
  EXPECT_THROW(exporter::scene_glb_bytes(in), Error);
}

TEST(GltfScene, GivenTargetsAndWeightsAreWrittenAsGiven) {
  const ThreeMeshes s;
  exporter::SceneGlbInput in = s.input();
  const size_t N = s.face.vertices.size();
  // Mesh 0: two targets of its own, weights per frame; mesh 1: a target and default weights only.
  in.meshes[0].frames = nullptr;
  in.meshes[0].targets = {std::vector<float>(N, 0.01f), std::vector<float>(N)};
  for (size_t i = 1; i < N; i += 3) in.meshes[0].targets[1][i] = -0.02f;
  in.meshes[0].target_names = {"jawOpen", "mouthClose"};
  for (int64_t t = 0; t < s.T; ++t) in.meshes[0].weights.insert(in.meshes[0].weights.end(), {float(t) / float(s.T), 0.5f});
  in.meshes[1].frames = nullptr;
  in.meshes[1].targets = {std::vector<float>(N, 0.003f)};
  in.meshes[1].target_names = {"tongueOut"};
  in.meshes[1].default_weights = {0.25f};
  in.interpolation = exporter::Interpolation::Step;
  const Glb g = parse(exporter::scene_glb_bytes(in));
  EXPECT_EQ(g.doc["meshes"][0]["extras"]["targetNames"], json({"jawOpen", "mouthClose"}));
  EXPECT_EQ(g.doc["meshes"][1]["weights"], json({0.25}));
  EXPECT_EQ(g.doc["animations"][0]["channels"].size(), 1u);
  EXPECT_EQ(g.doc["animations"][0]["samplers"][0]["interpolation"], "STEP");
  EXPECT_EQ(g.doc["extras"]["morph"], "targets");
  std::vector<float> frames;
  for (int64_t t = 0; t < s.T; ++t)
    for (size_t i = 0; i < N; ++i)
      frames.push_back(s.face.vertices[i] + in.meshes[0].weights[size_t(2 * t)] * in.meshes[0].targets[0][i] +
                       0.5f * in.meshes[0].targets[1][i]);
  EXPECT_LE(rebuilt_error(g, 0, frames, s.T), 1e-6);
  ASSERT_NE(channel_of(g, 0), nullptr);
  EXPECT_EQ(channel_of(g, 1), nullptr);
}

TEST(GltfScene, BadInputNamesTheMeshOrTheFrames) {
  const ThreeMeshes s;
  auto error_of = [](const exporter::SceneGlbInput& in) -> std::string {
    try {
      exporter::scene_glb_bytes(in);
    } catch (const Error& e) {
      return e.what();
    }
    return "(no error)";
  };
  exporter::SceneGlbInput in = s.input();
  in.meshes[1].source = "teeth.glb";
  in.meshes[1].faces.push_back(99999);
  in.meshes[1].faces.push_back(0);
  in.meshes[1].faces.push_back(1);
  EXPECT_NE(error_of(in).find("teeth.glb"), std::string::npos) << error_of(in);
  in = s.input();
  in.frames_name = "anim.npy";
  std::vector<float> nan = s.teeth_frames;
  nan[nan.size() - 1] = NAN;
  in.meshes[1].frames = nan.data();
  EXPECT_NE(error_of(in).find("anim.npy: frame 11 contains NaN"), std::string::npos) << error_of(in);
  in = s.input();
  in.meshes[2].frame_data.pop_back();
  EXPECT_NE(error_of(in).find("eye"), std::string::npos) << error_of(in);
  in = s.input();
  in.meshes[0].frames = nullptr;
  in.meshes[0].targets = {std::vector<float>(7)};
  in.meshes[0].target_names = {"short"};
  EXPECT_NE(error_of(in).find("morph target short"), std::string::npos) << error_of(in);
  in = s.input();
  in.primary = 3;
  EXPECT_NE(error_of(in).find("primary"), std::string::npos) << error_of(in);
  in = s.input();
  in.num_frames = 0;
  EXPECT_NE(error_of(in).find("no frames"), std::string::npos) << error_of(in);
}

// facecap's head fitted onto itself (every vertex its own source point): apply is the identity
// on the motion, so the file's head must rebuild the input frames.
class CliRetargetGlb : public ::testing::Test {
 protected:
  void SetUp() override {
    if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
    facecap_ = test::shared_path(kFacecap);
    if (facecap_.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
    dir_ = test::temp_dir("retarget_glb");
    const io::Scene scene = io::read_scene(facecap_);
    head_ = io::pick_scene_mesh(scene, "");
    const io::SceneMesh& h = scene.meshes[head_];
    retarget::Fit f;
    f.source = f.target = retarget::identity_of(h.as_mesh());
    f.source_name = f.target_name = facecap_;
    f.target_mesh = h.name;
    f.source_rest = f.target_rest = h.positions;
    f.target_triangles = h.triangles;
    for (int32_t v = 0; v < int32_t(h.num_vertices()); ++v) {
      f.corner.insert(f.corner.end(), {v, v, v});
      f.bary.insert(f.bary.end(), {1.f, 0.f, 0.f});
      f.offset.push_back(0);
      f.weight.push_back(1);
    }
    fit_ = dir_ + "/self.fit";
    retarget::write_fit(fit_, f);
    // 20 frames opening the jaw (facecap's own jawOpen target, up to weight 0.8).
    const io::MorphTarget* jaw = nullptr;
    for (const auto& t : h.targets)
      if (t.name == "jawOpen") jaw = &t;
    ASSERT_NE(jaw, nullptr);
    T_ = 20;
    for (int64_t t = 0; t < T_; ++t)
      for (size_t i = 0; i < h.positions.size(); ++i) frames_.push_back(h.positions[i] + 0.8f * std::sin(0.15f * float(t)) * jaw->deltas[i]);
    anim_ = dir_ + "/anim.npy";
    io::write_npy(anim_, io::Array::from_floats(frames_, {T_, int64_t(h.positions.size())}));
  }
  std::string facecap_, dir_, fit_, anim_;
  size_t head_ = 0;
  int64_t T_ = 0;
  std::vector<float> frames_;
};

TEST_F(CliRetargetGlb, WritesTheWholeSceneWithTheHeadAnimatedAndTheSpeechBeside) {
  const std::string wav = dir_ + "/speech.wav";  // 0.8 s of a tone: what the 20 frames last at 25 fps
  std::vector<float> tone(12800);
  for (size_t i = 0; i < tone.size(); ++i) tone[i] = 0.1f * std::sin(0.05f * float(i));
  io::write_wav(wav, tone, 16000);
  std::string output;
  const std::string out = dir_ + "/facecap_anim.glb";
  ASSERT_EQ(test::run_command("'" + test::cli_path() + "' retarget apply --fit '" + fit_ + "' --vertices '" + anim_ +
                                  "' --fps 25 --wav '" + wav + "' --out '" + out + "'",
                              &output),
            0)
      << output;
  EXPECT_NE(output.find("4 meshes (1 animated)"), std::string::npos) << output;
  EXPECT_TRUE(fs::exists(dir_ + "/facecap_anim.wav"));
  const std::vector<uint8_t> bytes = io::read_file(out);
  const Glb g = parse(std::string(bytes.begin(), bytes.end()));
  ASSERT_EQ(g.doc["nodes"].size(), 4u);
  std::vector<std::string> names;
  for (const json& n : g.doc["nodes"]) names.push_back(n["name"]);
  EXPECT_EQ(names, (std::vector<std::string>{"eyeLeft", "eyeRight", "head", "teeth"}));
  EXPECT_EQ(g.doc["extras"]["audio"], "facecap_anim.wav");
  // The character keeps its look: its material, KTX2 texture and texture coordinates.
  ASSERT_EQ(g.doc["materials"].size(), 1u);
  EXPECT_EQ(g.doc["materials"][0]["name"], "lambert5");
  ASSERT_EQ(g.doc["images"].size(), 1u);
  EXPECT_EQ(g.doc["images"][0]["mimeType"], "image/ktx2");
  EXPECT_EQ(g.doc["textures"][0]["extensions"]["KHR_texture_basisu"]["source"], 0);
  for (const json& m : g.doc["meshes"]) {
    EXPECT_EQ(m["primitives"][0]["material"], 0) << m["name"];
    EXPECT_TRUE(m["primitives"][0]["attributes"].contains("TEXCOORD_0")) << m["name"];
  }
  const io::Scene scene = io::read_scene(facecap_);
  EXPECT_LE(rebuilt_error(g, head_, frames_, T_), 1e-4 * g.doc["extras"]["face_size"].get<double>() * 1.0001);
  for (size_t m = 0; m < 4; ++m) {
    if (m == head_) continue;
    EXPECT_EQ(channel_of(g, m), nullptr) << names[m];  // eyes and upper teeth stay while the jaw opens
    std::vector<float> still;
    for (int64_t t = 0; t < T_; ++t) still.insert(still.end(), scene.meshes[m].positions.begin(), scene.meshes[m].positions.end());
    EXPECT_EQ(rebuilt_error(g, m, still, T_), 0.0) << names[m];
  }
}

TEST_F(CliRetargetGlb, BadInputExitsOneNamingTheFileAndWritesNothing) {
  struct Case {
    std::string what, args, needle;
  };
  const std::string corrupt = dir_ + "/corrupt.glb";
  const std::vector<uint8_t> bytes = io::read_file(facecap_);
  io::write_file_atomic(corrupt, bytes.data(), bytes.size() / 2);
  const std::string plain = test::source_dir() + "/models/synth_face.ply";
  const std::string not_audio = dir_ + "/noise.wav";
  io::write_file_atomic(not_audio, "not audio", 9);
  const std::vector<Case> cases = {
      {"corrupt scene", "--scene '" + corrupt + "'", "corrupt.glb"},
      {"another scene", "--scene '" + plain + "'", "synth_face.ply"},
      {"speech that is no audio", "--wav '" + not_audio + "'", "noise.wav"},
  };
  for (const Case& c : cases) {
    const std::string out = dir_ + "/bad.glb";
    std::string output;
    EXPECT_EQ(test::run_command("'" + test::cli_path() + "' retarget apply --fit '" + fit_ + "' --vertices '" + anim_ +
                                    "' " + c.args + " --out '" + out + "'",
                                &output),
              1)
        << c.what << ": " << output;
    EXPECT_NE(output.find(c.needle), std::string::npos) << c.what << ": " << output;
    EXPECT_FALSE(fs::exists(out)) << c.what;
    EXPECT_FALSE(fs::exists(dir_ + "/bad.wav")) << c.what;
  }
}

}  // namespace
