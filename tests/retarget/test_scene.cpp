// io::read_scene: glTF (node transforms, primitives, morph targets, meshopt, quantization,
// Draco), PLY/OBJ, Assimp; the real facecap.glb; malformed files.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/scene.h"
#include "scene_files.h"
#include "test_support.h"

namespace {

using codetalker::FormatError;
using codetalker::io::read_gltf_bytes;
using codetalker::io::read_scene;
using codetalker::io::Scene;
using nlohmann::json;
namespace sf = codetalker::test::scene_files;

TEST(Scene, FacecapHeadWithItsBlendshapes) {
  CT_REQUIRE_SHARED(path, "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb");
  const Scene s = read_scene(path);
  ASSERT_EQ(s.meshes.size(), 4u);
  const size_t head = codetalker::io::pick_scene_mesh(s, "");
  const auto& m = s.meshes[head];
  EXPECT_EQ(m.name, "head");
  EXPECT_EQ(m.num_vertices(), 2694);
  EXPECT_EQ(m.num_triangles(), 5032);
  ASSERT_EQ(m.targets.size(), 52u);
  EXPECT_EQ(m.targets.front().name, "browInnerUp");
  EXPECT_EQ(m.targets.back().name, "tongueOut");
  int jaw = -1;
  for (size_t t = 0; t < m.targets.size(); ++t) {
    if (m.targets[t].name == "jawOpen") jaw = static_cast<int>(t);
    if (m.targets[t].name == "mouthRollLower") {
      EXPECT_NEAR(m.targets[t].default_weight, 0.35, 0.01);
    }
  }
  ASSERT_GE(jaw, 0);
  // tongueOut's deltas are all zero; jawOpen moves the chin down (world y is up once the
  // node chain's 90-degree rotation is applied).
  for (float d : m.targets.back().deltas) ASSERT_EQ(d, 0.f);
  double dy = 0;
  for (size_t i = 1; i < m.targets[static_cast<size_t>(jaw)].deltas.size(); i += 3) dy += m.targets[static_cast<size_t>(jaw)].deltas[i];
  EXPECT_LT(dy, 0);
  // Eyes above the head's centre, left and right of it: the node chain is applied.
  auto centre = [](const codetalker::io::SceneMesh& mm, int c) {
    double s0 = 0;
    for (int64_t i = 0; i < mm.num_vertices(); ++i) s0 += mm.positions[static_cast<size_t>(3 * i + c)];
    return s0 / static_cast<double>(mm.num_vertices());
  };
  EXPECT_EQ(s.meshes[0].name, "eyeLeft");
  EXPECT_GT(centre(s.meshes[0], 1), centre(m, 1));
  EXPECT_GT(centre(s.meshes[1], 1), centre(m, 1));
  EXPECT_GT(std::abs(centre(s.meshes[0], 0) - centre(s.meshes[1], 0)), 0.3);
  EXPECT_EQ(s.meshes[codetalker::io::pick_scene_mesh(s, "teeth")].num_vertices(), 614);
  // Its one material and KTX2 texture, with the texture transform gltfpack's integer
  // texture coordinates need; every mesh has its coordinates.
  ASSERT_EQ(s.materials.size(), 1u);
  ASSERT_EQ(s.images.size(), 1u);
  EXPECT_EQ(s.images[0].mime_type, "image/ktx2");
  EXPECT_GT(s.images[0].bytes.size(), 10000u);
  EXPECT_EQ(s.materials[0].name, "lambert5");
  EXPECT_EQ(s.materials[0].image, 0);
  EXPECT_TRUE(s.materials[0].double_sided);
  EXPECT_FLOAT_EQ(s.materials[0].metallic, 0.f);
  ASSERT_TRUE(s.materials[0].uv_transform);
  EXPECT_NEAR(s.materials[0].uv_scale[0], 0.000238723, 1e-9);
  for (const auto& mm : s.meshes) {
    EXPECT_EQ(mm.material, 0) << mm.name;
    ASSERT_EQ(mm.texcoords.size(), size_t(mm.num_vertices()) * 2) << mm.name;
    // Integers (quantized), which the transform maps into [0, 1].
    for (size_t i = 0; i < mm.texcoords.size(); ++i) {
      const double u = mm.texcoords[i] * s.materials[0].uv_scale[i % 2] + s.materials[0].uv_offset[i % 2];
      ASSERT_TRUE(u > -0.01 && u < 1.01) << mm.name << " " << i << " " << mm.texcoords[i];
    }
  }
  EXPECT_EQ(codetalker::io::pick_scene_mesh(s, "3"), 3u);
  try {
    codetalker::io::pick_scene_mesh(s, "nose");
    FAIL() << "no mesh named nose";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("head: 2694 vertices"), std::string::npos) << e.what();
  }
}

TEST(Scene, NodeTransformsPrimitivesAndTargets) {
  const std::vector<uint8_t> glb = sf::transformed_glb();
  const Scene s = read_gltf_bytes(glb.data(), glb.size(), "t.glb");
  ASSERT_EQ(s.meshes.size(), 1u);
  const auto& m = s.meshes[0];
  EXPECT_EQ(m.name, "child");
  // Primitive 0: 4 float vertices, indexed quad; primitive 1: 3 normalized SHORT vertices,
  // not indexed. World = translate(10,0,0) * scale 2 * rotate 90 deg about z.
  ASSERT_EQ(m.num_vertices(), 7);
  ASSERT_EQ(m.num_triangles(), 3);
  const float expect[7][3] = {{10, 0, 0}, {10, 2, 0}, {8, 2, 0}, {8, 0, 0}, {10, 0, 2}, {10, 2, 2}, {9, 0, 2}};
  for (int v = 0; v < 7; ++v)
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(m.positions[static_cast<size_t>(3 * v + c)], expect[v][c], 1e-4) << v << "," << c;
  const std::vector<int32_t> tris = {0, 1, 2, 0, 2, 3, 4, 5, 6};
  EXPECT_EQ(m.triangles, tris);
  ASSERT_EQ(m.targets.size(), 1u);
  EXPECT_EQ(m.targets[0].name, "smile");
  EXPECT_FLOAT_EQ(m.targets[0].default_weight, 0.25f);
  // Delta (1,0,0) on vertex 0 rotated and scaled: (0,2,0); primitive 1 has no delta.
  EXPECT_NEAR(m.targets[0].deltas[1], 2, 1e-5);
  EXPECT_NEAR(m.targets[0].deltas[0], 0, 1e-5);
  for (size_t i = 12; i < 21; ++i) EXPECT_EQ(m.targets[0].deltas[i], 0.f);
}

TEST(Scene, MeshoptCompressedBufferViews) {
  const std::vector<uint8_t> glb = sf::meshopt_glb(false);
  const Scene s = read_gltf_bytes(glb.data(), glb.size(), "m.glb");
  ASSERT_EQ(s.meshes.size(), 1u);
  const auto& m = s.meshes[0];
  ASSERT_EQ(m.num_vertices(), sf::kGridVertices);
  // meshopt's index codec may rotate a triangle's corners (never its orientation).
  auto canonical = [](std::vector<int32_t> t) {
    for (size_t i = 0; i + 2 < t.size(); i += 3)
      while (t[i] > t[i + 1] || t[i] > t[i + 2]) std::rotate(t.begin() + i, t.begin() + i + 1, t.begin() + i + 3);
    return t;
  };
  ASSERT_EQ(canonical(m.triangles), canonical(sf::grid_triangles()));
  const std::vector<float> expect = sf::grid_positions();
  for (size_t i = 0; i < expect.size(); ++i) ASSERT_NEAR(m.positions[i], expect[i], 1e-6) << i;
  // The corrupt stream: an error naming the file and the bufferView.
  const std::vector<uint8_t> bad = sf::meshopt_glb(true);
  try {
    read_gltf_bytes(bad.data(), bad.size(), "bad.glb");
    FAIL() << "corrupt meshopt stream accepted";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.glb: bufferView"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("corrupt EXT_meshopt_compression"), std::string::npos) << e.what();
  }
}

TEST(Scene, DracoCompressedPrimitive) {
  const std::vector<uint8_t> glb = sf::draco_glb();
  const Scene s = read_gltf_bytes(glb.data(), glb.size(), "d.glb");
  ASSERT_EQ(s.meshes.size(), 1u);
  const auto& m = s.meshes[0];
  ASSERT_EQ(m.num_triangles(), static_cast<int64_t>(sf::grid_triangles().size() / 3));
  // Draco reorders vertices: every grid vertex must be found (14-bit quantization).
  const std::vector<float> expect = sf::grid_positions();
  for (size_t v = 0; v < expect.size() / 3; ++v) {
    double best = 1e9;
    for (int64_t w = 0; w < m.num_vertices(); ++w) {
      double d = 0;
      for (int c = 0; c < 3; ++c) d += std::pow(m.positions[static_cast<size_t>(3 * w + c)] - expect[3 * v + c], 2);
      best = std::min(best, std::sqrt(d));
    }
    EXPECT_LT(best, 1e-3) << v;
  }
  std::vector<uint8_t> bad = glb;
  for (size_t i = bad.size() - 40; i < bad.size(); ++i) bad[i] ^= 0x5a;
  EXPECT_THROW(read_gltf_bytes(bad.data(), bad.size(), "d.glb"), FormatError);
}

TEST(Scene, ExternalBufferAndOtherFormats) {
  const std::string dir = codetalker::test::temp_dir("scene_files");
  sf::write_gltf_with_bin(dir + "/ext.gltf");
  const Scene g = read_scene(dir + "/ext.gltf");
  ASSERT_EQ(g.meshes.size(), 1u);
  EXPECT_EQ(g.meshes[0].num_vertices(), sf::kGridVertices);
  // Assimp: an ASCII STL of two triangles.
  {
    std::ofstream o(dir + "/two.stl");
    o << "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\n"
         "facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
  }
  const Scene stl = read_scene(dir + "/two.stl");
  ASSERT_EQ(stl.meshes.size(), 1u);
  EXPECT_EQ(stl.meshes[0].num_triangles(), 2);
  EXPECT_EQ(stl.meshes[0].num_vertices(), 4);  // welded
  {
    std::ofstream o(dir + "/quad.obj");
    o << "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
  }
  const Scene obj = read_scene(dir + "/quad.obj");
  EXPECT_EQ(obj.meshes[0].num_triangles(), 2);
  EXPECT_EQ(obj.meshes[0].name, "quad.obj");
  // FBX (ASCII) and COLLADA through Assimp: a unit quad on a node moved 10 along x, the
  // fuzz seeds without their first byte (which picks the importer).
  for (const char* seed : {"quad.fbx", "quad.dae"}) {
    const std::vector<uint8_t> bytes = codetalker::io::read_file(codetalker::test::source_dir() + "/tests/fuzz/seeds/assimp/" + seed);
    const std::string path = dir + "/" + seed;
    codetalker::io::write_file_atomic(path, bytes.data() + 1, bytes.size() - 1);
    const Scene q = read_scene(path);
    ASSERT_EQ(q.meshes.size(), 1u) << seed;
    EXPECT_EQ(q.meshes[0].name, "quad") << seed;
    EXPECT_EQ(q.meshes[0].num_triangles(), 2) << seed;
    ASSERT_EQ(q.meshes[0].num_vertices(), 4) << seed;
    double lo = 1e9, hi = -1e9;
    for (int64_t v = 0; v < 4; ++v) lo = std::min(lo, double(q.meshes[0].positions[size_t(3 * v)])), hi = std::max(hi, double(q.meshes[0].positions[size_t(3 * v)]));
    EXPECT_NEAR(lo, 10, 1e-5) << seed;
    EXPECT_NEAR(hi, 11, 1e-5) << seed;
  }
  // Assimp's own crash (an FBX model connected as its own parent recurses until the stack
  // overflows, found by fuzz_assimp) ends as an error naming the file: Assimp runs in a child.
  {
    const std::vector<uint8_t> bytes = codetalker::io::read_file(
        codetalker::test::source_dir() + "/tests/fuzz/regressions/assimp/fbx-model-its-own-parent-stack-overflow");
    codetalker::io::write_file_atomic(dir + "/self.fbx", bytes.data() + 1, bytes.size() - 1);
    try {
      read_scene(dir + "/self.fbx");
      FAIL() << "self-parented FBX accepted";
    } catch (const FormatError& e) {
      EXPECT_NE(std::string(e.what()).find("self.fbx: Assimp crashed reading it"), std::string::npos) << e.what();
    }
    // An error Assimp reports comes back as it is, naming the file.
    codetalker::io::write_file_atomic(dir + "/junk.dae", "<COLLADA>", 9);
    try {
      read_scene(dir + "/junk.dae");
      FAIL() << "junk COLLADA accepted";
    } catch (const FormatError& e) {
      EXPECT_EQ(std::string(e.what()).rfind(dir + "/junk.dae: Assimp cannot read it", 0), 0u) << e.what();
      EXPECT_EQ(e.path(), dir + "/junk.dae");
    }
  }
  // A COLLADA character's materials: a textured one (its image a file in a folder beside it,
  // texture coordinates flipped to glTF's top-left origin) and a coloured one.
  {
    const std::string cdir = dir + "/character";
    std::filesystem::create_directories(cdir + "/textures");
    const std::vector<uint8_t> dae = codetalker::io::read_file(codetalker::test::source_dir() + "/tests/retarget/data/textured_character.dae");
    codetalker::io::write_file_atomic(cdir + "/char.dae", dae.data(), dae.size());
    const std::string png = "\x89PNG\r\n\x1a\n(a PNG's bytes)";
    codetalker::io::write_file_atomic(cdir + "/textures/skin.png", png.data(), png.size());
    const Scene c = read_scene(cdir + "/char.dae");
    ASSERT_EQ(c.meshes.size(), 2u);
    ASSERT_EQ(c.materials.size(), 2u);
    ASSERT_EQ(c.images.size(), 1u);
    EXPECT_EQ(c.images[0].mime_type, "image/png");
    EXPECT_EQ(std::string(c.images[0].bytes.begin(), c.images[0].bytes.end()), png);
    const auto& face = c.meshes[0].name == "face" ? c.meshes[0] : c.meshes[1];
    const auto& tooth = c.meshes[0].name == "face" ? c.meshes[1] : c.meshes[0];
    ASSERT_GE(face.material, 0);
    EXPECT_EQ(c.materials[size_t(face.material)].name, "skin");
    EXPECT_EQ(c.materials[size_t(face.material)].image, 0);
    EXPECT_FLOAT_EQ(c.materials[size_t(face.material)].metallic, 0.f);
    ASSERT_EQ(face.texcoords.size(), size_t(face.num_vertices()) * 2);
    for (int64_t v = 0; v < face.num_vertices(); ++v) {  // (s, t) = (x / 2, y / 4), t flipped
      EXPECT_NEAR(face.texcoords[size_t(2 * v)], 0.5 * face.positions[size_t(3 * v)], 1e-6) << v;
      EXPECT_NEAR(face.texcoords[size_t(2 * v + 1)], 1.0 - 0.25 * face.positions[size_t(3 * v + 1)], 1e-6) << v;
    }
    ASSERT_GE(tooth.material, 0);
    const auto& enamel = c.materials[size_t(tooth.material)];
    EXPECT_EQ(enamel.name, "enamel");
    EXPECT_EQ(enamel.image, -1);
    EXPECT_NEAR(enamel.base_color[0], 0.9, 1e-6);
    EXPECT_NEAR(enamel.base_color[2], 0.7, 1e-6);
    EXPECT_TRUE(tooth.texcoords.empty());
  }
  // An FBX rig: its blendshape channel read as a named morph target with its deltas, and no
  // default pose (the channel's DeformPercent of 25 is not what Assimp reports).
  {
    const Scene rig = read_scene(codetalker::test::source_dir() + "/tests/retarget/data/blendshape_quad.fbx");
    ASSERT_EQ(rig.meshes.size(), 1u);
    ASSERT_EQ(rig.meshes[0].targets.size(), 1u);
    const auto& jaw = rig.meshes[0].targets[0];
    EXPECT_EQ(jaw.name, "jawOpen");
    EXPECT_EQ(jaw.default_weight, 0.f);
    const std::vector<float> deltas = {0, -0.5f, 0, 0, -0.5f, 0, 0, 0, 0, 0, 0, 0};
    ASSERT_EQ(jaw.deltas.size(), deltas.size());
    for (size_t i = 0; i < deltas.size(); ++i) EXPECT_NEAR(jaw.deltas[i], deltas[i], 1e-6) << i;
  }
  // Another extension never reaches Assimp's other importers.
  {
    std::ofstream o(dir + "/head.md5mesh");
    o << "MD5Version 10\n";
  }
  try {
    read_scene(dir + "/head.md5mesh");
    FAIL() << ".md5mesh accepted";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("head.md5mesh: unknown scene format \".md5mesh\""), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(".fbx, .dae"), std::string::npos) << e.what();
  }
}

void expect_error(const std::vector<uint8_t>& bytes, const std::string& what) {
  try {
    read_gltf_bytes(bytes.data(), bytes.size(), "x.glb");
    FAIL() << "accepted; expected " << what;
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("x.glb: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
}

TEST(Scene, MalformedGltfIsRefusedNamingTheFile) {
  // An accessor stating 2^31 elements in a 48-byte bufferView: refused before allocating.
  json j = sf::grid_json();
  j["accessors"][0]["count"] = 2147483647;
  expect_error(sf::glb(j, sf::grid_bin()), "too large");
  j = sf::grid_json();
  j["accessors"][0]["count"] = 100000;
  expect_error(sf::glb(j, sf::grid_bin()), "do not fit");
  j = sf::grid_json();
  j["bufferViews"][0]["byteLength"] = 1 << 30;
  expect_error(sf::glb(j, sf::grid_bin()), "outside buffer");
  std::vector<uint8_t> nan_bin = sf::grid_bin();
  const float nan = std::nanf("");
  std::memcpy(nan_bin.data() + 4, &nan, 4);
  expect_error(sf::glb(sf::grid_json(), nan_bin), "not finite");
  j = sf::grid_json();
  j["meshes"][0]["primitives"][0]["indices"] = 7;
  expect_error(sf::glb(j, sf::grid_bin()), "accessor");
  j = sf::grid_json();
  j["nodes"][0]["children"] = {0};
  expect_error(sf::glb(j, sf::grid_bin()), "appears twice");
  j = sf::grid_json();  // a chain of 1,000 nodes: refused, not a stack overflow
  j["nodes"] = json::array();
  for (int n = 0; n < 1000; ++n) j["nodes"].push_back({{"children", {n + 1}}});
  j["nodes"].push_back({{"mesh", 0}});
  j["scenes"] = {{{"nodes", {0}}}};
  expect_error(sf::glb(j, sf::grid_bin()), "deeper than 256");
  const std::string text = "{\"asset\": ";
  expect_error(std::vector<uint8_t>(text.begin(), text.end()), "not valid glTF JSON");
  std::vector<uint8_t> cut = sf::glb(sf::grid_json(), sf::grid_bin());
  cut.resize(cut.size() - 10);
  expect_error(cut, "GLB header states");
}

TEST(Scene, PlyWithoutFacesOrWithNanIsRefused) {
  const std::string dir = codetalker::test::temp_dir("scene_bad");
  {
    std::ofstream o(dir + "/nofaces.ply");
    o << "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
  }
  EXPECT_THROW(read_scene(dir + "/nofaces.ply"), FormatError);
  {
    std::ofstream o(dir + "/nan.obj");
    o << "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n";
  }
  try {
    read_scene(dir + "/nan.obj");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("nan.obj"), std::string::npos) << e.what();
  }
}

}  // namespace
