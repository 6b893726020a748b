// Edge-directed anti-aliasing on the CPU. Only pixels on luminance edges (a few
// per cent of a face render: the silhouette and occlusion boundaries) do more than
// a neighbourhood test, so the pass costs a few milliseconds at 800x800, where the
// same filter as a llvmpipe fragment shader cost ~90 ms per frame.
#include <algorithm>
#include <cmath>
#include <vector>

#include "codetalker/render/renderer.h"

namespace codetalker::render {

void fxaa(const Image& in, Image& out) {
  const int w = in.width, h = in.height;
  out.width = w;
  out.height = h;
  out.rgb = in.rgb;
  if (w < 3 || h < 3) return;
  std::vector<float> luma(size_t(w) * h);
  for (size_t i = 0; i < luma.size(); ++i) {
    const uint8_t* p = in.rgb.data() + 3 * i;
    luma[i] = (0.299f * p[0] + 0.587f * p[1] + 0.114f * p[2]) / 255.0f;
  }
  auto L = [&](int x, int y) {
    x = std::clamp(x, 0, w - 1);
    y = std::clamp(y, 0, h - 1);
    return luma[size_t(y) * w + x];
  };
  constexpr int kMaxSteps = 12;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float lc = L(x, y), ln = L(x, y - 1), ls = L(x, y + 1), le = L(x + 1, y), lw = L(x - 1, y);
      const float lmin = std::min({lc, ln, ls, le, lw}), lmax = std::max({lc, ln, ls, le, lw});
      const float range = lmax - lmin;
      if (range < std::max(0.0312f, 0.125f * lmax)) continue;
      const float lne = L(x + 1, y - 1), lnw = L(x - 1, y - 1), lse = L(x + 1, y + 1), lsw = L(x - 1, y + 1);
      const float horizontal =
          2 * std::fabs(ln + ls - 2 * lc) + std::fabs(lne + lse - 2 * le) + std::fabs(lnw + lsw - 2 * lw);
      const float vertical =
          2 * std::fabs(le + lw - 2 * lc) + std::fabs(lne + lnw - 2 * ln) + std::fabs(lse + lsw - 2 * ls);
      const bool along_x = horizontal >= vertical;  // the edge runs along x: blend across y
      const float l_neg = along_x ? ln : lw, l_pos = along_x ? ls : le;
      const float g_neg = std::fabs(l_neg - lc), g_pos = std::fabs(l_pos - lc);
      const int side = g_neg >= g_pos ? -1 : 1;  // towards the steeper neighbour
      const float l_side = side < 0 ? l_neg : l_pos;
      const float l_edge = 0.5f * (lc + l_side), threshold = 0.25f * std::max(g_neg, g_pos);
      // Luminance on the edge line (between this row/column and the neighbour's), k pixels along it.
      auto on_edge = [&](int k) {
        return along_x ? 0.5f * (L(x + k, y) + L(x + k, y + side)) : 0.5f * (L(x, y + k) + L(x + side, y + k));
      };
      int d1 = 1, d2 = 1;
      float e1 = on_edge(-1) - l_edge, e2 = on_edge(1) - l_edge;
      bool end1 = std::fabs(e1) >= threshold, end2 = std::fabs(e2) >= threshold;
      for (int i = 0; i < kMaxSteps && !(end1 && end2); ++i) {
        if (!end1) end1 = std::fabs(e1 = on_edge(-++d1) - l_edge) >= threshold;
        if (!end2) end2 = std::fabs(e2 = on_edge(++d2) - l_edge) >= threshold;
      }
      const float e_near = d1 < d2 ? e1 : e2;
      // Blend only on the side of the edge that the nearer end says this pixel is on.
      const float edge_blend =
          ((e_near < 0) != (lc - l_edge < 0)) ? 0.5f - float(std::min(d1, d2)) / float(d1 + d2) : 0.0f;
      const float average = (2 * (ln + ls + le + lw) + lne + lnw + lse + lsw) / 12.0f;
      float sub = std::clamp(std::fabs(average - lc) / range, 0.0f, 1.0f);
      sub = sub * sub * (3 - 2 * sub);
      const float blend = std::max(edge_blend, 0.75f * sub * sub);
      const int nx = along_x ? x : std::clamp(x + side, 0, w - 1), ny = along_x ? std::clamp(y + side, 0, h - 1) : y;
      const uint8_t* c = in.pixel(x, y);
      const uint8_t* n = in.pixel(nx, ny);
      uint8_t* o = out.pixel(x, y);
      for (int k = 0; k < 3; ++k) o[k] = uint8_t(std::lround((1 - blend) * c[k] + blend * n[k]));
    }
  }
}

}  // namespace codetalker::render
