// Rendering (EGL/llvmpipe), PNG and video (libav*) tests.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/render/animation.h"
#include "codetalker/render/png.h"
#include "codetalker/render/renderer.h"
#include "codetalker/render/video.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace codetalker;
using namespace codetalker::render;

namespace {

const char* kFlame = "data/TimoBolkart+voca/template/FLAME_sample.ply";
const char* kBiwi = "data/Doubiiu+CodeTalker/BIWI/BIWI.ply";
const char* kFlameMasks = "data/psyai-net+SelfTalk_release/vocaset/FLAME_masks.pkl";
const char* kBiwiLips = "data/Doubiiu+CodeTalker/BIWI/regions/lve.txt";

bool is_background(const uint8_t* p, uint8_t bg) { return p[0] == bg && p[1] == bg && p[2] == bg; }

struct Stats {
  int64_t face_pixels = 0;
  double cx = 0, cy = 0;
  int64_t non_grey = 0;
  int64_t border_not_bg = 0;
};

Stats stats(const Image& img, uint8_t bg) {
  Stats s;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const uint8_t* p = img.pixel(x, y);
      // Top, left and right edges (the neck is cut off at the bottom of the frame).
      const bool border = x == 0 || y == 0 || x == img.width - 1;
      if (!is_background(p, bg)) {
        ++s.face_pixels;
        s.cx += x;
        s.cy += y;
        if (border) ++s.border_not_bg;
        if (std::abs(int(p[0]) - int(p[1])) > 1 || std::abs(int(p[1]) - int(p[2])) > 1) ++s.non_grey;
      }
    }
  if (s.face_pixels) s.cx /= double(s.face_pixels), s.cy /= double(s.face_pixels);
  return s;
}

// Pixel position of a world point for the settings' pinhole camera (camera at z=1).
void project(const RenderSettings& s, const float* v, double& px, double& py) {
  const double depth = s.camera_position[2] - v[2];
  px = s.cx + s.fx * (v[0] - s.camera_position[0]) / depth;
  py = s.cy - s.fy * (v[1] - s.camera_position[1]) / depth;
}

std::vector<int64_t> read_index_list(const std::string& path) {
  std::ifstream in(path);
  std::vector<int64_t> out;
  std::string tok;
  while (std::getline(in, tok, ',')) out.push_back(std::stoll(tok));
  return out;
}

// Opens the mouth: lip vertices below the lips' mean height move down by `drop`.
std::vector<float> open_mouth(const io::Mesh& m, const std::vector<int64_t>& lips, float drop) {
  std::vector<float> v = m.vertices;
  double mean_y = 0;
  for (int64_t i : lips) mean_y += v[size_t(3 * i + 1)];
  mean_y /= double(lips.size());
  for (int64_t i : lips)
    if (v[size_t(3 * i + 1)] < mean_y) v[size_t(3 * i + 1)] -= drop;
  return v;
}

// Bounding box (pixels) of the projected vertices in `idx`, padded.
struct Box {
  int x0, y0, x1, y1;
};
Box projected_box(const RenderSettings& s, const std::vector<float>& v, const std::vector<int64_t>& idx,
                  int pad) {
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (int64_t i : idx) {
    double px, py;
    project(s, &v[size_t(3 * i)], px, py);
    x0 = std::min(x0, px), y0 = std::min(y0, py), x1 = std::max(x1, px), y1 = std::max(y1, py);
  }
  return {int(x0) - pad, int(y0) - pad, int(x1) + pad, int(y1) + pad};
}

int64_t changed_pixels(const Image& a, const Image& b, int x0, int y0, int x1, int y1, bool inside) {
  int64_t n = 0;
  for (int y = 0; y < a.height; ++y)
    for (int x = 0; x < a.width; ++x) {
      const bool in = x >= x0 && x <= x1 && y >= y0 && y <= y1;
      if (in != inside) continue;
      const uint8_t* p = a.pixel(x, y);
      const uint8_t* q = b.pixel(x, y);
      if (std::abs(int(p[0]) - int(q[0])) > 8) ++n;
    }
  return n;
}

std::vector<int64_t> flame_lips() {
  const std::string path = test::shared_path(kFlameMasks);
  if (path.empty()) return {};
  auto masks = io::pickle::load_array_dict(path);
  std::vector<int64_t> out;
  for (double d : masks.at("lips").to_doubles()) out.push_back(int64_t(d));
  return out;
}

}  // namespace

// ---------------------------------------------------------------- geometry

TEST(RenderNormals, ClosedForm) {
  // Two triangles of a unit square in z=0 (normal +z) and one folded up in
  // the x=1 plane, sharing vertex 1 and 2: the shared vertices average.
  const float v[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 1, 0, 1};
  const std::vector<int32_t> f = {0, 1, 2, 0, 2, 3, 1, 4, 2};
  float n[15];
  vertex_normals(v, 5, f, n);
  // Vertex 0, 3: only +z faces.
  EXPECT_FLOAT_EQ(n[2], 1.0f);
  EXPECT_FLOAT_EQ(n[11], 1.0f);
  // Triangle (1,4,2): (0,0,1)x(0,1,0)... e1 = (0,0,1), e2 = (0,1,0) -> (-1,0,0).
  // Vertex 4: only that face.
  EXPECT_FLOAT_EQ(n[12], -1.0f);
  EXPECT_FLOAT_EQ(n[14], 0.0f);
  // Vertex 1: one +z face and one -x face -> (-1, 0, 1)/sqrt2.
  EXPECT_NEAR(n[3], -std::sqrt(0.5f), 1e-6);
  EXPECT_NEAR(n[5], std::sqrt(0.5f), 1e-6);
  // Vertex 2: two +z faces (unit-normal sum, not area) and one -x -> (-1,0,2)/sqrt5.
  EXPECT_NEAR(n[6], -1.0f / std::sqrt(5.0f), 1e-6);
  EXPECT_NEAR(n[8], 2.0f / std::sqrt(5.0f), 1e-6);
}

TEST(RenderNormals, IsolatedVertexGetsPlusZ) {
  const float v[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5};
  float n[12];
  vertex_normals(v, 4, {0, 1, 2}, n);
  EXPECT_EQ(n[9], 0.0f);
  EXPECT_EQ(n[11], 1.0f);
}

TEST(RenderSettings, ReleasedIntrinsics) {
  RenderSettings v = settings_for(Dataset::Vocaset, 800);
  EXPECT_DOUBLE_EQ(v.fx, 4754.97941935 / 2);
  EXPECT_DOUBLE_EQ(v.cx, 400);
  RenderSettings b = settings_for(Dataset::Biwi, 400);
  EXPECT_DOUBLE_EQ(b.fy, 4754.97941935 / 8 / 2);
  EXPECT_DOUBLE_EQ(b.cy, 200);
  EXPECT_THROW(settings_for(Dataset::Biwi, 801), Error);
  EXPECT_EQ(parse_dataset("biwi"), Dataset::Biwi);
  EXPECT_EQ(parse_dataset("VOCASET"), Dataset::Vocaset);
  EXPECT_THROW(parse_dataset("flame"), Error);
  EXPECT_EQ(dataset_fps(Dataset::Vocaset), 30);
  EXPECT_EQ(dataset_fps(Dataset::Biwi), 25);
}

TEST(RenderSetup, RejectsBadFaces) {
  EXPECT_THROW(Renderer({0, 1, 3}, 3, RenderSettings{}), Error);
  EXPECT_THROW(Renderer({0, 1}, 3, RenderSettings{}), Error);
  EXPECT_THROW(Renderer({0, -1, 2}, 3, RenderSettings{}), Error);
}

// ---------------------------------------------------------------- images

TEST(RenderImage, TriangleCoversItsProjection) {
  // A triangle at z=0 facing the camera; check pixels inside/outside its
  // projected footprint (closed-form pinhole projection).
  RenderSettings s = settings_for(Dataset::Vocaset, 200);
  s.aa = AntiAliasing::None;
  const float v[] = {-0.01f, -0.01f, 0, 0.01f, -0.01f, 0, 0.0f, 0.01f, 0};
  Renderer r({0, 1, 2}, 3, s);
  Image img = r.render(v);
  ASSERT_EQ(img.width, 200);
  double px, py;
  project(s, &v[0], px, py);  // bottom-left corner
  // f = 2377.5*0.25 = 594.4 px/m at depth 1 -> +-5.9 px around the centre.
  EXPECT_NEAR(px, 100 - 5.94, 0.01);
  EXPECT_FALSE(is_background(img.pixel(100, 100), 0));    // centre of the triangle
  EXPECT_FALSE(is_background(img.pixel(100, 104), 0));    // near the bottom edge
  EXPECT_TRUE(is_background(img.pixel(100, 92), 0));      // above the apex (y=100-5.9)
  EXPECT_TRUE(is_background(img.pixel(90, 100), 0));      // left of it
  EXPECT_TRUE(is_background(img.pixel(100, 108), 0));     // below the base
  // Facing the lights head-on: a mid grey (metallic 0.8 base 0.3), r = g = b.
  const uint8_t* c = img.pixel(100, 100);
  EXPECT_EQ(c[0], c[1]);
  EXPECT_EQ(c[1], c[2]);
  EXPECT_GT(c[0], 60);
  EXPECT_LT(c[0], 250);
}

TEST(RenderImage, BackFacesAreDrawn) {
  // The same triangle wound the other way is still drawn (no culling).
  RenderSettings s = settings_for(Dataset::Vocaset, 200);
  const float v[] = {-0.01f, -0.01f, 0, 0.0f, 0.01f, 0, 0.01f, -0.01f, 0};
  Renderer r({0, 1, 2}, 3, s);
  Image img = r.render(v);
  EXPECT_FALSE(is_background(img.pixel(100, 100), 0));
}

TEST(RenderFlame, FacePresentCentredGreyAndDeterministic) {
  CT_REQUIRE_SHARED(path, kFlame);
  io::Mesh mesh = io::read_mesh(path);
  for (bool white : {false, true}) {
    RenderSettings s = settings_for(Dataset::Vocaset, 400, white);
    Renderer r(mesh.faces, mesh.num_vertices(), s);
    Image a = r.render(mesh.vertices.data());
    const uint8_t bg = white ? 255 : 0;
    Stats st = stats(a, bg);
    // The head covers a large part of the image but not its top/left/right edges.
    EXPECT_GT(st.face_pixels, 0.15 * 400 * 400) << "white=" << white;
    EXPECT_LT(st.face_pixels, 0.9 * 400 * 400);
    EXPECT_EQ(st.border_not_bg, 0);
    // The mesh is centred at the origin: pixels centred near the image centre.
    EXPECT_NEAR(st.cx, 200, 25);
    EXPECT_NEAR(st.cy, 200, 40);
    EXPECT_EQ(st.non_grey, 0);
    EXPECT_TRUE(is_background(a.pixel(0, 0), bg));
    EXPECT_TRUE(is_background(a.pixel(399, 399), bg));
    // Deterministic: again, and from a second renderer.
    Image b = r.render(mesh.vertices.data());
    EXPECT_EQ(a.rgb, b.rgb);
    Renderer r2(mesh.faces, mesh.num_vertices(), s);
    EXPECT_EQ(r2.render(mesh.vertices.data()).rgb, a.rgb);
    if (!white) write_png(test::temp_dir("render_flame") + "/flame_black.png", a);
  }
}

TEST(RenderFlame, MouthRegionChangesWhenOpened) {
  CT_REQUIRE_SHARED(path, kFlame);
  CT_REQUIRE_SHARED(masks, kFlameMasks);
  io::Mesh mesh = io::read_mesh(path);
  std::vector<int64_t> lips = flame_lips();
  ASSERT_GT(lips.size(), 100u);
  std::vector<float> opened = open_mouth(mesh, lips, 0.006f);
  RenderSettings s = settings_for(Dataset::Vocaset, 400);
  Renderer r(mesh.faces, mesh.num_vertices(), s);
  Image closed_img = r.render(mesh.vertices.data());
  Image open_img = r.render(opened.data());
  Box box = projected_box(s, opened, lips, 6);
  const std::string dir = test::temp_dir("render_flame_mouth");
  write_png(dir + "/closed.png", closed_img);
  write_png(dir + "/open.png", open_img);
  const int64_t inside = changed_pixels(closed_img, open_img, box.x0, box.y0, box.x1, box.y1, true);
  const int64_t outside = changed_pixels(closed_img, open_img, box.x0, box.y0, box.x1, box.y1, false);
  EXPECT_GT(inside, 200) << "mouth box " << box.x0 << "," << box.y0 << " - " << box.x1 << "," << box.y1;
  // Smooth normals of vertices next to the lips change a little; far away nothing does.
  EXPECT_LT(outside, inside / 10);
}

TEST(RenderBiwi, FacePresentAndMouthOpens) {
  CT_REQUIRE_SHARED(path, kBiwi);
  CT_REQUIRE_SHARED(lips_path, kBiwiLips);
  io::Mesh mesh = io::read_mesh(path);
  ASSERT_EQ(mesh.num_faces(), 46068);
  RenderSettings s = settings_for(Dataset::Biwi, 400);
  Renderer r(mesh.faces, mesh.num_vertices(), s);
  Image closed_img = r.render(mesh.vertices.data());
  Stats st = stats(closed_img, 0);
  EXPECT_GT(st.face_pixels, 0.1 * 400 * 400);
  EXPECT_EQ(st.border_not_bg, 0);
  EXPECT_NEAR(st.cx, 200, 30);
  EXPECT_NEAR(st.cy, 200, 50);
  EXPECT_EQ(st.non_grey, 0);
  std::vector<int64_t> lips = read_index_list(lips_path);
  ASSERT_GT(lips.size(), 1000u);
  // BIWI is ~4x FLAME's scale (f/8 instead of f/2).
  std::vector<float> opened = open_mouth(mesh, lips, 0.024f);
  Image open_img = r.render(opened.data());
  const std::string dir = test::temp_dir("render_biwi");
  write_png(dir + "/closed.png", closed_img);
  write_png(dir + "/open.png", open_img);
  Box box = projected_box(s, opened, lips, 6);
  const int64_t inside = changed_pixels(closed_img, open_img, box.x0, box.y0, box.x1, box.y1, true);
  const int64_t outside = changed_pixels(closed_img, open_img, box.x0, box.y0, box.x1, box.y1, false);
  EXPECT_GT(inside, 200);
  EXPECT_LT(outside, inside / 10);
  EXPECT_EQ(r.render(mesh.vertices.data()).rgb, closed_img.rgb);
}

TEST(RenderImage, RotationTurnsTheHead) {
  CT_REQUIRE_SHARED(path, kFlame);
  io::Mesh mesh = io::read_mesh(path);
  RenderSettings s = settings_for(Dataset::Vocaset, 200);
  Image front = Renderer(mesh.faces, mesh.num_vertices(), s).render(mesh.vertices.data());
  s.rotation = {0, 1.5707963, 0};  // 90 degrees about y: a profile
  Image side = Renderer(mesh.faces, mesh.num_vertices(), s).render(mesh.vertices.data());
  Stats a = stats(front, 0), b = stats(side, 0);
  EXPECT_NE(front.rgb, side.rgb);
  // A profile of the head is about as wide as the frontal view is (the head is
  // roughly as deep as wide) but the face pixels move.
  EXPECT_GT(b.face_pixels, a.face_pixels / 3);
}

// ---------------------------------------------------------------- text, PNG

// FXAA on a hard edge: a half-plane below a line of slope 0.3, drawn aliased (pixel centres
// in or out). Against the exact area coverage of each pixel, the filtered image is closer
// than the aliased one, and pixels away from the edge are untouched.
TEST(RenderFxaa, SmoothsAStairEdgeTowardsItsTrueCoverage) {
  const int w = 96, h = 64;
  auto line_y = [](double x) { return 0.3 * x + 17.3; };
  Image aliased{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  std::vector<double> coverage(size_t(w) * h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool in = y + 0.5 > line_y(x + 0.5);
      std::memset(aliased.pixel(x, y), in ? 200 : 0, 3);
      double c = 0;  // 16x16 supersampled coverage of the pixel square
      for (int i = 0; i < 16; ++i)
        for (int j = 0; j < 16; ++j) c += (y + (j + 0.5) / 16 > line_y(x + (i + 0.5) / 16)) ? 1 : 0;
      coverage[size_t(y) * w + x] = 200.0 * c / 256.0;
    }
  Image smooth;
  fxaa(aliased, smooth);
  ASSERT_EQ(smooth.width, w);
  ASSERT_EQ(smooth.height, h);
  double err_aliased = 0, err_smooth = 0;
  int edge = 0, intermediate = 0;
  for (int y = 2; y < h - 2; ++y)
    for (int x = 2; x < w - 2; ++x) {
      const double truth = coverage[size_t(y) * w + x];
      const int a = aliased.pixel(x, y)[0], f = smooth.pixel(x, y)[0];
      EXPECT_EQ(smooth.pixel(x, y)[0], smooth.pixel(x, y)[2]);  // grey stays grey
      if (std::fabs(y + 0.5 - line_y(x + 0.5)) > 3) {
        EXPECT_EQ(f, a) << "away from the edge at " << x << "," << y;
        continue;
      }
      ++edge;
      if (f > 0 && f < 200) ++intermediate;
      err_aliased += std::fabs(a - truth);
      err_smooth += std::fabs(f - truth);
    }
  EXPECT_GT(intermediate, w / 2);
  EXPECT_LT(err_smooth, 0.7 * err_aliased) << "over " << edge << " edge pixels";
}

TEST(RenderFxaa, FlameRenderDiffersFromTheAliasedOneOnlyAlongEdges) {
  CT_REQUIRE_SHARED(path, kFlame);
  io::Mesh mesh = io::read_mesh(path);
  RenderSettings s = settings_for(Dataset::Vocaset, 400);
  EXPECT_EQ(s.aa, AntiAliasing::Fxaa);  // the default
  Image smooth = Renderer(mesh.faces, mesh.num_vertices(), s).render(mesh.vertices.data());
  s.aa = AntiAliasing::None;
  Image aliased = Renderer(mesh.faces, mesh.num_vertices(), s).render(mesh.vertices.data());
  int64_t changed = 0, face = 0;
  for (int y = 0; y < 400; ++y)
    for (int x = 0; x < 400; ++x) {
      if (!is_background(aliased.pixel(x, y), 0)) ++face;
      if (std::memcmp(aliased.pixel(x, y), smooth.pixel(x, y), 3) != 0) ++changed;
    }
  EXPECT_GT(changed, 200);          // the silhouette at least
  EXPECT_LT(changed, face / 10);    // smooth shading inside the face is left alone
  EXPECT_TRUE(is_background(smooth.pixel(0, 0), 0));
}

TEST(RenderText, CairoLabelsWidthAndInk) {
  EXPECT_EQ(text_width("", 20), 0);
  // Wider for more text and for a larger size; a proportional face ("W" wider than "i").
  EXPECT_GT(text_width("Ours", 20), text_width("GT", 20));
  EXPECT_GT(text_width("GT", 40), text_width("GT", 20) * 3 / 2);
  EXPECT_GT(text_width("WWW", 20), text_width("iii", 20));
  const TextMetrics m = text_metrics("GT", 20);
  EXPECT_GE(m.height, 20);
  EXPECT_LE(m.height, 30);
  EXPECT_GT(m.ascent, 10);
  Image img;
  img.width = 80, img.height = 40;
  img.rgb.assign(80 * 40 * 3, 0);
  const uint8_t white[3] = {255, 255, 255};
  const int w = draw_text(img, "Hi", 10, 5, 20, white);
  EXPECT_EQ(w, text_width("Hi", 20));
  // Ink: fully covered pixels (the H's stems), anti-aliased edges in between, and nothing
  // outside the line box (a few pixels of slack for overhangs).
  int64_t full = 0, partial = 0, outside = 0;
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 80; ++x) {
      const uint8_t v = img.pixel(x, y)[0];
      EXPECT_EQ(v, img.pixel(x, y)[1]);
      full += v == 255;
      partial += v > 0 && v < 255;
      if (v && (x < 8 || x > 10 + w + 2 || y < 3 || y > 5 + m.height + 2)) ++outside;
    }
  EXPECT_GT(full, 40);
  EXPECT_GT(partial, 10);
  EXPECT_EQ(outside, 0);
  // Blended over a background in the ink colour; upper and lower case differ.
  Image a = img, b = img;
  a.rgb.assign(a.rgb.size(), 0), b.rgb.assign(b.rgb.size(), 0);
  draw_text(a, "ab", 1, 1, 12, white);
  draw_text(b, "AB", 1, 1, 12, white);
  EXPECT_NE(a.rgb, b.rgb);
  // Clipped at the image's edges without error.
  draw_text(img, "clipped", 70, 35, 20, white);
  draw_text(img, "clipped", -30, -10, 20, white);
}

TEST(RenderPng, RoundTripAndBadFile) {
  Image img;
  img.width = 7, img.height = 5;
  img.rgb.resize(7 * 5 * 3);
  for (size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = uint8_t(i * 37 % 251);
  const std::string dir = test::temp_dir("render_png");
  write_png(dir + "/a.png", img);
  Image back = read_png(dir + "/a.png");
  EXPECT_EQ(back.width, 7);
  EXPECT_EQ(back.height, 5);
  EXPECT_EQ(back.rgb, img.rgb);
  { std::ofstream(dir + "/bad.png") << "not a png"; }
  EXPECT_THROW(read_png(dir + "/bad.png"), FormatError);
  EXPECT_THROW(write_png(dir + "/no/such/dir/a.png", img), Error);
  EXPECT_FALSE(fs::exists(dir + "/no"));
}

// ---------------------------------------------------------------- animations, video

TEST(RenderAnimation, LoadChecksTheVertexCount) {
  const std::string dir = test::temp_dir("render_load");
  std::vector<float> data(2 * 4 * 3, 0.5f);
  io::write_npy(dir + "/a.npy", io::Array::from_floats(data, {2, 12}));
  io::write_npy(dir + "/b.npy", io::Array::from_floats(data, {2, 4, 3}));
  Animation a = load_animation(dir + "/a.npy", 4);
  EXPECT_EQ(a.num_frames, 2);
  EXPECT_EQ(a.frames.size(), 24u);
  EXPECT_EQ(load_animation(dir + "/b.npy", 4).num_frames, 2);
  try {
    load_animation(dir + "/a.npy", 5);
    FAIL() << "no error";
  } catch (const FormatError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("a.npy"), std::string::npos) << what;
    EXPECT_NE(what.find("5 vertices"), std::string::npos) << what;
    EXPECT_NE(what.find("4-vertex"), std::string::npos) << what;
  }
  data[3] = std::nanf("");
  io::write_npy(dir + "/c.npy", io::Array::from_floats(data, {2, 12}));
  EXPECT_THROW(load_animation(dir + "/c.npy", 4), FormatError);
}

namespace {
// A 1-vertex-wide synthetic animation of FLAME: the mouth opens and closes.
std::vector<float> flame_motion(const io::Mesh& mesh, const std::vector<int64_t>& lips, int frames) {
  std::vector<float> out;
  for (int t = 0; t < frames; ++t) {
    std::vector<float> f = open_mouth(mesh, lips, 0.006f * float(t % 5) / 4.0f);
    out.insert(out.end(), f.begin(), f.end());
  }
  return out;
}
}  // namespace

TEST(RenderVideo, DecodesBackWithFramesFpsAndAudio) {
  CT_REQUIRE_SHARED(path, kFlame);
  CT_REQUIRE_SHARED(masks, kFlameMasks);
  CT_REQUIRE_SHARED(wav, "data/TimoBolkart+voca/audio/test_sentence.wav");
  io::Mesh mesh = io::read_mesh(path);
  const int frames = 45;  // 1.5 s at 30 fps; the speech is 5.1 s -> cut
  std::vector<float> anim = flame_motion(mesh, flame_lips(), frames);
  io::Audio audio = io::read_audio(wav);
  const std::string dir = test::temp_dir("render_video");
  RenderJob job;
  job.faces = mesh.faces;
  job.num_vertices = mesh.num_vertices();
  job.clips = {Clip{anim.data(), frames, "ours"}};
  job.settings = settings_for(Dataset::Vocaset, 256);
  job.fps = 30;
  job.audio = audio.samples;
  job.audio_sample_rate = audio.sample_rate;
  job.video_path = dir + "/cut.mp4";
  job.frames_dir = dir + "/frames";
  job.preset = "ultrafast";
  std::vector<std::string> logs;
  job.log = [&](const std::string& m) { logs.push_back(m); };
  RenderSummary sum = render_animation(job);
  EXPECT_EQ(sum.frames, frames);
  EXPECT_EQ(sum.audio_adjustment, std::llround(1.5 * audio.sample_rate) - int64_t(audio.samples.size()));
  ASSERT_EQ(logs.size(), 1u);
  EXPECT_NE(logs[0].find("cutting"), std::string::npos) << logs[0];

  VideoProbe p = probe_video(job.video_path);
  EXPECT_EQ(p.width, 256);
  EXPECT_EQ(p.height, 256);
  EXPECT_DOUBLE_EQ(p.fps, 30.0);
  EXPECT_EQ(p.video_frames, frames);
  EXPECT_EQ(p.video_codec, "h264");
  EXPECT_EQ(p.pixel_format, "yuv420p");
  ASSERT_TRUE(p.has_audio);
  EXPECT_EQ(p.audio_codec, "aac");
  EXPECT_EQ(p.audio_sample_rate, 22050);  // 22000 Hz is no AAC rate: the next one up
  // Audio lasts as long as the video, within one AAC frame.
  EXPECT_NEAR(p.audio_seconds, 1.5, 1024.0 / p.audio_sample_rate + 1e-6);
  EXPECT_NEAR(p.duration_seconds, 1.5, 0.05);

  // The PNG frames are exactly what was encoded (before compression).
  int pngs = 0;
  for (const auto& e : fs::directory_iterator(job.frames_dir)) pngs += e.path().extension() == ".png";
  EXPECT_EQ(pngs, frames);
  Image png0 = read_png(job.frames_dir + "/frame_000000.png");
  Image direct = Renderer(mesh.faces, mesh.num_vertices(), job.settings).render(anim.data());
  EXPECT_EQ(png0.rgb, direct.rgb);
  // The decoded first frame is close to it (lossy H.264 + yuv420p).
  ASSERT_EQ(p.first_frame_rgb.size(), direct.rgb.size());
  double err = 0;
  for (size_t i = 0; i < direct.rgb.size(); ++i) err += std::abs(int(p.first_frame_rgb[i]) - int(direct.rgb[i]));
  EXPECT_LT(err / double(direct.rgb.size()), 3.0);
  // No temporary file left behind.
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
}

TEST(RenderVideo, ShortAudioIsPaddedAndSideBySideHasLabels) {
  CT_REQUIRE_SHARED(path, kFlame);
  CT_REQUIRE_SHARED(masks, kFlameMasks);
  io::Mesh mesh = io::read_mesh(path);
  const int frames = 25;
  std::vector<float> a = flame_motion(mesh, flame_lips(), frames);
  std::vector<float> b = flame_motion(mesh, flame_lips(), 20);  // shorter: holds its last frame
  std::vector<float> tone(16000 / 2);  // 0.5 s of 16 kHz, the video is 1 s
  for (size_t i = 0; i < tone.size(); ++i) tone[i] = 0.3f * std::sin(0.05f * float(i));
  const std::string dir = test::temp_dir("render_sbs");
  RenderJob job;
  job.faces = mesh.faces;
  job.num_vertices = mesh.num_vertices();
  job.clips = {Clip{a.data(), frames, "GT"}, Clip{b.data(), 20, "Ours"}};
  job.settings = settings_for(Dataset::Vocaset, 200);
  job.fps = 25;
  job.audio = tone;
  job.audio_sample_rate = 16000;
  job.video_path = dir + "/sbs.mp4";
  job.frames_dir = dir + "/frames";
  job.labels = true;
  job.preset = "ultrafast";
  std::vector<std::string> logs;
  job.log = [&](const std::string& m) { logs.push_back(m); };
  RenderSummary sum = render_animation(job);
  EXPECT_EQ(sum.width, 400);
  EXPECT_EQ(sum.audio_adjustment, 8000);
  ASSERT_EQ(logs.size(), 2u);  // the short clip, the padded audio
  EXPECT_NE(logs[1].find("padding"), std::string::npos) << logs[1];
  VideoProbe p = probe_video(job.video_path);
  EXPECT_EQ(p.width, 400);
  EXPECT_EQ(p.height, 200);
  EXPECT_EQ(p.video_frames, frames);
  EXPECT_DOUBLE_EQ(p.fps, 25.0);
  EXPECT_EQ(p.audio_sample_rate, 16000);
  EXPECT_NEAR(p.audio_seconds, 1.0, 1024.0 / 16000 + 1e-6);

  // Last frame: the right tile shows b's frame 19 (held), the left a's frame 24.
  Image last = read_png(job.frames_dir + "/frame_000024.png");
  RenderSettings s = job.settings;
  Renderer r(mesh.faces, mesh.num_vertices(), s);
  Image left = r.render(a.data() + size_t(24) * mesh.vertices.size());
  Image right = r.render(b.data() + size_t(19) * mesh.vertices.size());
  const int font_px = label_font_px(200);
  const int label_rows = font_px / 3 + text_metrics("GT", font_px).height + 3;  // the labels' line boxes
  int64_t diff_left = 0, diff_right = 0, ink = 0;
  for (int y = 0; y < 200; ++y)
    for (int x = 0; x < 200; ++x) {
      const bool label_area = y < label_rows;
      if (label_area) {
        ink += last.pixel(x, y)[0] == 255;
        ink += last.pixel(x + 200, y)[0] == 255;
        continue;
      }
      diff_left += std::memcmp(last.pixel(x, y), left.pixel(x, y), 3) != 0;
      diff_right += std::memcmp(last.pixel(x + 200, y), right.pixel(x, y), 3) != 0;
    }
  EXPECT_EQ(diff_left, 0);
  EXPECT_EQ(diff_right, 0);
  // The labels' ink, counted from the same text drawn alone (fully covered pixels).
  Image g;
  g.width = 200, g.height = 40;
  g.rgb.assign(size_t(200) * 40 * 3, 0);
  const uint8_t white[3] = {255, 255, 255};
  draw_text(g, "GT", 10, 0, font_px, white);
  draw_text(g, "Ours", 100, 0, font_px, white);
  int64_t expect_ink = 0;
  for (size_t i = 0; i < g.rgb.size(); i += 3) expect_ink += g.rgb[i] == 255;
  EXPECT_EQ(ink, expect_ink);
}

TEST(RenderVideo, UnwritableOutputLeavesNothing) {
  CT_REQUIRE_SHARED(path, kFlame);
  io::Mesh mesh = io::read_mesh(path);
  const std::string dir = test::temp_dir("render_unwritable");
  RenderJob job;
  job.faces = mesh.faces;
  job.num_vertices = mesh.num_vertices();
  job.clips = {Clip{mesh.vertices.data(), 1, ""}};
  job.settings = settings_for(Dataset::Vocaset, 64);
  job.video_path = dir + "/missing/dir/out.mp4";
  job.quiet = true;
  try {
    render_animation(job);
    FAIL() << "no error";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("out.mp4"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir + "/missing"));
  job.video_path = dir + "/out.unknownext";
  EXPECT_THROW(render_animation(job), Error);
  EXPECT_TRUE(fs::is_empty(dir));
}

// A video as users send it (H.264 + AAC in MP4): the speech path reads its audio track.
TEST(RenderVideo, SpeechIsReadFromAVideosAudioTrack) {
  const std::string dir = test::temp_dir("video_audio_track");
  std::vector<float> speech(16000);  // 1 s of a voiced tone at 16 kHz
  for (size_t i = 0; i < speech.size(); ++i) {
    const double t = double(i) / 16000;
    speech[i] = float(0.3 * std::sin(2 * M_PI * 150 * t) + 0.15 * std::sin(2 * M_PI * 450 * t));
  }
  VideoOptions o;
  o.width = o.height = 64;
  o.fps = 25;
  o.preset = "ultrafast";
  o.audio = speech;
  o.audio_sample_rate = 16000;
  o.num_frames = 25;
  const std::string path = dir + "/clip.mp4";
  {
    VideoWriter w(path, o);
    std::vector<uint8_t> rgb(64 * 64 * 3, 90);
    for (int f = 0; f < 25; ++f) w.write_frame(rgb.data(), 64 * 3);
    w.finish();
  }
  const io::Audio a = io::load_speech_16k(path);
  EXPECT_EQ(a.sample_rate, 16000);
  EXPECT_NEAR(double(a.samples.size()), 16000.0, 1100.0);  // AAC frames of 1024
  // Best-lag signal-to-error ratio (AAC priming may shift by up to a frame).
  double best = -1e9;
  for (int lag = -2048; lag <= 2048; lag += 1) {
    double sig = 0, err = 0;
    for (size_t i = 2000; i < 14000; ++i) {
      const long j = long(i) + lag;
      if (j < 0 || size_t(j) >= a.samples.size()) continue;
      sig += double(speech[i]) * speech[i];
      err += (double(a.samples[size_t(j)]) - speech[i]) * (double(a.samples[size_t(j)]) - speech[i]);
    }
    if (err > 0) best = std::max(best, 10 * std::log10(sig / err));
  }
  EXPECT_GT(best, 15.0);
}

// ---------------------------------------------------------------- framing
namespace {
// Foreground bounding box (pixels) of an image on a black background.
struct Extent {
  int x0 = 1 << 30, y0 = 1 << 30, x1 = -1, y1 = -1;
  int width() const { return x1 - x0 + 1; }
  int height() const { return y1 - y0 + 1; }
};
Extent foreground(const Image& img) {
  Extent e;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      if (!is_background(img.pixel(x, y), 0)) e.x0 = std::min(e.x0, x), e.y0 = std::min(e.y0, y), e.x1 = std::max(e.x1, x), e.y1 = std::max(e.y1, y);
  return e;
}
}  // namespace

TEST(RenderFraming, AnyMeshFillsTheFrameWhateverItsSizeAndPlace) {
  const io::Mesh face = io::read_mesh(test::source_dir() + "/models/synth_face.ply");
  std::vector<float> big = face.vertices;  // x100 and far from the origin (centimetres, a scene)
  for (size_t i = 0; i < big.size(); ++i) big[i] = big[i] * 100.f + (i % 3 == 0 ? 500.f : i % 3 == 1 ? -300.f : 200.f);
  const RenderSettings released = settings_for(Dataset::Vocaset, 400);
  // The bundled head and FLAME sit in the released camera's view: kept as they are.
  EXPECT_TRUE(in_view(released, face.vertices.data(), face.num_vertices()));
  const std::string flame = test::shared_path(kFlame);
  if (!flame.empty()) {
    const io::Mesh f = io::read_mesh(flame);
    EXPECT_TRUE(in_view(released, f.vertices.data(), f.num_vertices())) << "FLAME keeps the released camera";
  }
  EXPECT_EQ(camera_for_mesh(released, face.vertices.data(), face.num_vertices()).camera_position, released.camera_position);
  // The moved one does not (off camera: nothing of it would be drawn); its box is framed.
  EXPECT_FALSE(in_view(released, big.data(), face.num_vertices()));
  Renderer off(face.faces, face.num_vertices(), released);
  EXPECT_EQ(stats(off.render(big.data()), 0).face_pixels, 0);
  const RenderSettings framed = camera_for_mesh(released, big.data(), face.num_vertices());
  EXPECT_TRUE(in_view(framed, big.data(), face.num_vertices()));
  Renderer r(face.faces, face.num_vertices(), framed);
  const Image img = r.render(big.data());
  const Extent e = foreground(img);
  // The head fills ~80 % of the frame's larger side, centred, nothing cut at the edges.
  EXPECT_NEAR(std::max(e.width(), e.height()), 0.8 * 400, 0.08 * 400) << e.x0 << "," << e.y0 << " " << e.x1 << "," << e.y1;
  EXPECT_GT(e.x0, 0);
  EXPECT_GT(e.y0, 0);
  EXPECT_LT(e.x1, 399);
  EXPECT_LT(e.y1, 399);
  EXPECT_NEAR(0.5 * (e.x0 + e.x1), 200, 10);
  EXPECT_NEAR(0.5 * (e.y0 + e.y1), 200, 10);
  // Framing is scale and place invariant: the bundled head framed the same way looks the same.
  Renderer r0(face.faces, face.num_vertices(), frame_bounding_box(released, face.vertices.data(), face.num_vertices()));
  const Stats a = stats(img, 0), b = stats(r0.render(face.vertices.data()), 0);
  EXPECT_NEAR(double(a.face_pixels), double(b.face_pixels), 0.01 * double(b.face_pixels));
  write_png(test::temp_dir("render_framing") + "/framed.png", img);
}
