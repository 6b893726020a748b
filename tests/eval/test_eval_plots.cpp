#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "codetalker/eval/codebook.h"
#include "codetalker/eval/lips.h"
#include "codetalker/eval/plot.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::eval;
namespace fs = std::filesystem;

namespace {
std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}
uint32_t be32(const std::string& s, size_t at) {
  return (uint32_t(uint8_t(s[at])) << 24) | (uint32_t(uint8_t(s[at + 1])) << 16) |
         (uint32_t(uint8_t(s[at + 2])) << 8) | uint32_t(uint8_t(s[at + 3]));
}
}  // namespace

// ---------------------------------------------------------------- codebook

TEST(EvalCodebook, CountsPerplexityAndDeadCodes) {
  CodebookUsage u = codebook_usage({0, 0, 1, 3}, 4);
  EXPECT_EQ(u.counts, (std::vector<int64_t>{2, 1, 0, 1}));
  EXPECT_EQ(u.total, 4);
  EXPECT_EQ(u.used, 3);
  EXPECT_EQ(u.dead_codes, (std::vector<int64_t>{2}));
  // H = -(0.5 ln 0.5 + 2 * 0.25 ln 0.25) = 1.5 ln 2  ->  perplexity 2^1.5 (up to the 1e-10 guard)
  EXPECT_NEAR(u.perplexity, std::pow(2.0, 1.5), 1e-8);
  std::vector<int64_t> all;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 256; ++k) all.push_back(k);
  EXPECT_NEAR(codebook_usage(all, 256).perplexity, 256.0, 1e-4);  // 1e-10 guard: -6.6e-6
  EXPECT_NEAR(codebook_usage(std::vector<int64_t>(50, 7), 256).perplexity, 1.0, 1e-6);  // collapsed
  EXPECT_THROW(codebook_usage({0, 4}, 4), Error);
  EXPECT_THROW(codebook_usage({-1}, 4), Error);
  EXPECT_THROW(codebook_usage({}, 4), Error);
  EXPECT_THROW(codebook_usage({0}, 0), Error);
}

TEST(EvalCodebook, WritesPngSvgAndCsv) {
  std::string d = test::temp_dir("eval_codebook");
  CodebookUsage u = codebook_usage({0, 0, 1, 3, 3, 3}, 4);
  write_codebook_usage(d + "/usage", u, "test split");
  std::string png = slurp(d + "/usage.png");
  ASSERT_GT(png.size(), 24u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_EQ(be32(png, 16), 960u);  // IHDR width
  EXPECT_EQ(be32(png, 20), 540u);
  EXPECT_NE(slurp(d + "/usage.svg").find("<svg"), std::string::npos);
  EXPECT_EQ(slurp(d + "/usage.csv"), "code,count,fraction\n0,2,0.333333333\n1,1,0.166666667\n2,0,0\n3,3,0.5\n");
  EXPECT_NE(format_codebook_usage(u).find("dead 1"), std::string::npos);
}

// ---------------------------------------------------------------- plots

TEST(EvalPlot, NiceTicksCoverTheRange) {
  auto t = nice_ticks(0, 1, 5);
  ASSERT_FALSE(t.empty());
  EXPECT_DOUBLE_EQ(t.front(), 0.0);
  EXPECT_NEAR(t.back(), 1.0, 1e-12);
  EXPECT_NEAR(t[1] - t[0], 0.2, 1e-12);
  auto u = nice_ticks(-0.013, 0.027, 4);
  EXPECT_GE(u.front(), -0.013);
  EXPECT_LE(u.back(), 0.027 + 1e-12);
  EXPECT_NEAR(u[1] - u[0], 0.01, 1e-12);
  auto w = nice_ticks(0, 2, 8);
  EXPECT_NEAR(w[1] - w[0], 0.25, 1e-12);
}

TEST(EvalPlot, LinePlotFormatsAndBadInput) {
  std::string d = test::temp_dir("eval_plot");
  LinePlot p;
  p.title = "t";
  p.xlabel = "time (s)";
  p.ylabel = "distance";
  p.series = {{"GT", {0, 1, 2}, {0, 1, 0}}, {"pred", {0, 1, 2}, {0.5, 0.5, 0.2}}};
  write_line_plot(d + "/a.png", p);
  write_line_plot(d + "/a.SVG", p);
  EXPECT_EQ(slurp(d + "/a.png").substr(1, 3), "PNG");
  EXPECT_NE(slurp(d + "/a.SVG").find("<svg"), std::string::npos);
  EXPECT_THROW(write_line_plot(d + "/a.jpg", p), Error);
  p.series[1].y[1] = NAN;
  EXPECT_THROW(write_line_plot(d + "/nan.png", p), Error);
  EXPECT_FALSE(fs::exists(d + "/nan.png"));
  EXPECT_FALSE(fs::exists(d + "/a.jpg"));
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(d)) n += (void(e), 1);
  EXPECT_EQ(n, 2u);  // no temporaries left behind
}

// ---------------------------------------------------------------- lips

TEST(EvalLips, DistanceClosedForm) {
  Motion m;
  m.frames = 2;
  m.vertices = 3;
  m.data = {0, 0, 0, 0, 1, 0, 0, 0, 0, /* frame 1 */ 0, 0, 0, 3, 5, 0, 0, 1, 0};
  auto d = lip_distance(m, {1, 2});
  ASSERT_EQ(d.size(), 2u);
  EXPECT_DOUBLE_EQ(d[0], 1.0);
  EXPECT_DOUBLE_EQ(d[1], 5.0);
  EXPECT_THROW(lip_distance(m, {1, 3}), Error);
}

TEST(EvalLips, FindLipPairOnASyntheticMouth) {
  // Two strips (upper lip y=1, lower lip y=0.9) joined only at the far ends.
  io::Mesh mesh;
  const int W = 11;
  for (int row = 0; row < 4; ++row)
    for (int i = 0; i < W; ++i) {
      float y = row < 2 ? 1.0f + 0.2f * row : 0.9f - 0.2f * (row - 2);
      mesh.vertices.insert(mesh.vertices.end(), {static_cast<float>(i - W / 2), y, 0.f});
    }
  auto idx = [&](int row, int i) { return row * W + i; };
  for (int pair : {0, 2})
    for (int i = 0; i + 1 < W; ++i) {
      int a = idx(pair, i), b = idx(pair, i + 1), c = idx(pair + 1, i), e = idx(pair + 1, i + 1);
      mesh.faces.insert(mesh.faces.end(), {a, b, c, b, e, c});
    }
  // corners: join row 0 and row 2 at both ends
  mesh.faces.insert(mesh.faces.end(), {idx(0, 0), idx(2, 0), idx(2, 1), idx(0, W - 1), idx(2, W - 1), idx(2, W - 2)});
  std::vector<int64_t> region;
  for (int64_t v = 0; v < mesh.num_vertices(); ++v) region.push_back(v);
  LipPair p = find_lip_pair(mesh, region, 0.05, 4);
  EXPECT_EQ(p.upper, idx(0, W / 2));
  EXPECT_EQ(p.lower, idx(2, W / 2));
}

TEST(EvalLips, DefaultsReproduceFromTheReleasedMeshes) {
  CT_REQUIRE_SHARED(flame, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  CT_REQUIRE_SHARED(flame_lve, "data/uuembodiedsocialai+FaceDiffuser/data/vocaset/regions/lve.txt");
  LipPair f = find_lip_pair(io::read_mesh(flame), read_region(flame_lve, false, 5023));
  EXPECT_EQ(f.upper, default_lip_pair(5023).upper);
  EXPECT_EQ(f.lower, default_lip_pair(5023).lower);
  CT_REQUIRE_SHARED(biwi, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  CT_REQUIRE_SHARED(biwi_lve, "data/Doubiiu+CodeTalker/BIWI/regions/lve.txt");
  LipPair b = find_lip_pair(io::read_mesh(biwi), read_region(biwi_lve, false, 23370));
  EXPECT_EQ(b.upper, default_lip_pair(23370).upper);
  EXPECT_EQ(b.lower, default_lip_pair(23370).lower);
  EXPECT_EQ(default_lip_pair(100).upper, -1);
}
