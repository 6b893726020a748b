// Labels drawn with cairo's text rendering (its "toy" API: a sans-serif face
// found through fontconfig, anti-aliased), blended over an RGB image.
#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>

#include "codetalker/io/error.h"
#include "codetalker/render/animation.h"

namespace codetalker::render {

namespace {

struct SurfaceFree {
  void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct ContextFree {
  void operator()(cairo_t* c) const { cairo_destroy(c); }
};
using Surface = std::unique_ptr<cairo_surface_t, SurfaceFree>;
using Context = std::unique_ptr<cairo_t, ContextFree>;

void set_font(cairo_t* cr, int size_px) {
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_BOLD);
  cairo_set_font_size(cr, std::max(1, size_px));
}

// A 1x1 context, enough to measure text.
Context measuring_context(Surface& keep) {
  keep.reset(cairo_image_surface_create(CAIRO_FORMAT_A8, 1, 1));
  Context cr(cairo_create(keep.get()));
  if (cairo_status(cr.get()) != CAIRO_STATUS_SUCCESS) throw Error("cairo: cannot create a drawing context");
  return cr;
}

}  // namespace

TextMetrics text_metrics(const std::string& text, int size_px) {
  Surface s;
  Context cr = measuring_context(s);
  set_font(cr.get(), size_px);
  cairo_font_extents_t fe;
  cairo_font_extents(cr.get(), &fe);
  cairo_text_extents_t te;
  cairo_text_extents(cr.get(), text.c_str(), &te);
  TextMetrics m;
  m.width = static_cast<int>(std::ceil(te.x_advance));
  m.ascent = static_cast<int>(std::ceil(fe.ascent));
  m.height = static_cast<int>(std::ceil(fe.ascent + fe.descent));
  return m;
}

int label_font_px(int tile_height) { return std::max(10, tile_height / 25); }

int text_width(const std::string& text, int size_px) { return text.empty() ? 0 : text_metrics(text, size_px).width; }

int draw_text(Image& image, const std::string& text, int x, int y, int size_px, const uint8_t rgb[3]) {
  if (text.empty()) return 0;
  const TextMetrics m = text_metrics(text, size_px);
  const int pad = std::max(2, size_px / 4);  // glyphs may reach past their advance box
  const int w = m.width + 2 * pad, h = m.height + 2 * pad;
  Surface s(cairo_image_surface_create(CAIRO_FORMAT_A8, w, h));
  Context cr(cairo_create(s.get()));
  if (cairo_status(cr.get()) != CAIRO_STATUS_SUCCESS) throw Error("cairo: cannot create a drawing context");
  set_font(cr.get(), size_px);
  cairo_set_source_rgba(cr.get(), 0, 0, 0, 1);
  cairo_move_to(cr.get(), pad, pad + m.ascent);
  cairo_show_text(cr.get(), text.c_str());
  cairo_surface_flush(s.get());
  const unsigned char* a = cairo_image_surface_get_data(s.get());
  const int stride = cairo_image_surface_get_stride(s.get());
  for (int j = 0; j < h; ++j) {
    const int py = y - pad + j;
    if (py < 0 || py >= image.height) continue;
    for (int i = 0; i < w; ++i) {
      const int px = x - pad + i;
      const int alpha = a[j * stride + i];
      if (px < 0 || px >= image.width || alpha == 0) continue;
      uint8_t* p = image.pixel(px, py);
      for (int k = 0; k < 3; ++k) p[k] = static_cast<uint8_t>((rgb[k] * alpha + p[k] * (255 - alpha) + 127) / 255);
    }
  }
  return m.width;
}

}  // namespace codetalker::render
