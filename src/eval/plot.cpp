#include "codetalker/eval/plot.h"

#include <cairo-svg.h>
#include <cairo.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::eval {

std::vector<double> nice_ticks(double lo, double hi, int target) {
  if (!(hi > lo)) return {lo};
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  std::vector<double> t;
  for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step)
    t.push_back(std::fabs(v) < step * 1e-9 ? 0.0 : v);
  return t;
}

namespace {

enum class Format { Png, Svg };

Format format_of(const std::string& path) {
  std::string l = path;
  std::transform(l.begin(), l.end(), l.begin(), [](unsigned char c) { return std::tolower(c); });
  auto ends = [&](const char* e) {
    std::string s(e);
    return l.size() >= s.size() && l.compare(l.size() - s.size(), s.size(), s) == 0;
  };
  if (ends(".png")) return Format::Png;
  if (ends(".svg")) return Format::Svg;
  throw Error(path + ": plot files must end in .png or .svg");
}

cairo_status_t write_cb(void* closure, const unsigned char* data, unsigned int length) {
  return std::fwrite(data, 1, length, static_cast<std::FILE*>(closure)) == length ? CAIRO_STATUS_SUCCESS
                                                                                   : CAIRO_STATUS_WRITE_ERROR;
}

// Renders with `draw(cr)` onto a surface of the file's format and writes it atomically.
void render(const std::string& path, int w, int h, const std::function<void(cairo_t*)>& draw) {
  if (w < 100 || h < 100 || w > 10000 || h > 10000) throw Error(path + ": plot size out of range");
  Format f = format_of(path);
  io::write_file_atomic(path, [&](std::FILE* out) {
    cairo_surface_t* s = f == Format::Png ? cairo_image_surface_create(CAIRO_FORMAT_ARGB32, w, h)
                                          : cairo_svg_surface_create_for_stream(write_cb, out, w, h);
    std::unique_ptr<cairo_surface_t, void (*)(cairo_surface_t*)> sg(s, cairo_surface_destroy);
    cairo_t* cr = cairo_create(s);
    std::unique_ptr<cairo_t, void (*)(cairo_t*)> cg(cr, cairo_destroy);
    draw(cr);
    cairo_status_t st = cairo_status(cr);
    if (st != CAIRO_STATUS_SUCCESS) throw Error(path + ": cairo: " + cairo_status_to_string(st));
    cg.reset();
    if (f == Format::Png) {
      st = cairo_surface_write_to_png_stream(s, write_cb, out);
    } else {
      cairo_surface_finish(s);
      st = cairo_surface_status(s);
    }
    if (st != CAIRO_STATUS_SUCCESS) throw Error(path + ": cairo: " + cairo_status_to_string(st));
  });
}

std::string tick_label(double v, double step) {
  char buf[32];
  int decimals = 0;  // fewest decimals that show the step exactly (0.25 -> 2)
  while (decimals < 6) {
    double scaled = step * std::pow(10.0, decimals);
    if (std::fabs(scaled - std::round(scaled)) < 1e-6 * std::max(1.0, scaled)) break;
    ++decimals;
  }
  if (std::fabs(v) >= 1e5 || (v != 0 && std::fabs(v) < 1e-4))
    std::snprintf(buf, sizeof buf, "%.2g", v);
  else
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

const double kColors[][3] = {{0.00, 0.00, 0.00}, {0.84, 0.15, 0.16}, {0.12, 0.47, 0.71}, {0.17, 0.63, 0.17},
                             {1.00, 0.50, 0.05}, {0.58, 0.40, 0.74}, {0.55, 0.34, 0.29}, {0.89, 0.47, 0.76}};

struct Frame {
  double x0, y0, x1, y1;  // plot area in device units (y0 top)
  double xlo, xhi, ylo, yhi;
  double px(double x) const { return x0 + (x - xlo) / (xhi - xlo) * (x1 - x0); }
  double py(double y) const { return y1 - (y - ylo) / (yhi - ylo) * (y1 - y0); }
};

void text_at(cairo_t* cr, const std::string& s, double x, double y, double ax, double ay) {
  cairo_text_extents_t e;
  cairo_text_extents(cr, s.c_str(), &e);
  cairo_move_to(cr, x - e.x_bearing - ax * e.width, y - e.y_bearing - ay * e.height);
  cairo_show_text(cr, s.c_str());
}

// Background, axes, ticks, labels, title. Returns the plot frame.
Frame draw_axes(cairo_t* cr, int w, int h, const std::string& title, const std::string& xl, const std::string& yl,
                double xlo, double xhi, double ylo, double yhi, bool integer_x) {
  Frame f{80, 40, w - 24.0, h - 60.0, xlo, xhi, ylo, yhi};
  if (!(f.xhi > f.xlo)) f.xhi = f.xlo + 1;
  if (!(f.yhi > f.ylo)) {
    f.ylo -= 0.5;
    f.yhi += 0.5;
  }
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, 13);
  cairo_set_line_width(cr, 1);
  // grid + ticks
  std::vector<double> yt = nice_ticks(f.ylo, f.yhi), xt = nice_ticks(f.xlo, f.xhi, integer_x ? 8 : 8);
  if (integer_x) xt.erase(std::remove_if(xt.begin(), xt.end(), [](double v) { return v != std::floor(v); }), xt.end());
  double ystep = yt.size() > 1 ? yt[1] - yt[0] : 1, xstep = xt.size() > 1 ? xt[1] - xt[0] : 1;
  for (double v : yt) {
    double y = f.py(v);
    cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
    cairo_move_to(cr, f.x0, y);
    cairo_line_to(cr, f.x1, y);
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, f.x0 - 5, y);
    cairo_line_to(cr, f.x0, y);
    cairo_stroke(cr);
    text_at(cr, tick_label(v, ystep), f.x0 - 8, y, 1.0, 0.5);
  }
  for (double v : xt) {
    double x = f.px(v);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, x, f.y1);
    cairo_line_to(cr, x, f.y1 + 5);
    cairo_stroke(cr);
    text_at(cr, tick_label(v, integer_x ? std::max(1.0, xstep) : xstep), x, f.y1 + 8, 0.5, 0.0);
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_rectangle(cr, f.x0, f.y0, f.x1 - f.x0, f.y1 - f.y0);
  cairo_stroke(cr);
  text_at(cr, xl, (f.x0 + f.x1) / 2, h - 22.0, 0.5, 0.0);
  cairo_save(cr);
  cairo_translate(cr, 18, (f.y0 + f.y1) / 2);
  cairo_rotate(cr, -M_PI / 2);
  text_at(cr, yl, 0, 0, 0.5, 0.5);
  cairo_restore(cr);
  cairo_set_font_size(cr, 15);
  text_at(cr, title, (f.x0 + f.x1) / 2, 12, 0.5, 0.0);
  cairo_set_font_size(cr, 13);
  return f;
}

}  // namespace

void write_line_plot(const std::string& path, const LinePlot& p) {
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const Series& s : p.series) {
    if (s.x.size() != s.y.size()) throw Error(path + ": series '" + s.label + "' has unequal x and y lengths");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]))
        throw Error(path + ": series '" + s.label + "' holds a NaN/Inf at point " + std::to_string(i));
      xlo = std::min(xlo, s.x[i]);
      xhi = std::max(xhi, s.x[i]);
      ylo = std::min(ylo, s.y[i]);
      yhi = std::max(yhi, s.y[i]);
    }
  }
  if (!std::isfinite(xlo)) throw Error(path + ": nothing to plot (no points)");
  const double pad = (yhi - ylo) * 0.05;
  ylo -= pad;
  yhi += pad;
  render(path, p.width, p.height, [&](cairo_t* cr) {
    Frame f = draw_axes(cr, p.width, p.height, p.title, p.xlabel, p.ylabel, xlo, xhi, ylo, yhi, false);
    cairo_save(cr);
    cairo_rectangle(cr, f.x0, f.y0, f.x1 - f.x0, f.y1 - f.y0);
    cairo_clip(cr);
    cairo_set_line_width(cr, 1.6);
    cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
    for (size_t k = 0; k < p.series.size(); ++k) {
      const Series& s = p.series[k];
      const double* c = kColors[k % 8];
      cairo_set_source_rgb(cr, c[0], c[1], c[2]);
      for (size_t i = 0; i < s.x.size(); ++i) {
        if (i == 0)
          cairo_move_to(cr, f.px(s.x[i]), f.py(s.y[i]));
        else
          cairo_line_to(cr, f.px(s.x[i]), f.py(s.y[i]));
      }
      cairo_stroke(cr);
    }
    cairo_restore(cr);
    // legend (top right, inside the plot)
    double lw = 0;
    for (const Series& s : p.series) {
      cairo_text_extents_t e;
      cairo_text_extents(cr, s.label.c_str(), &e);
      lw = std::max(lw, e.x_advance);
    }
    const double bx = f.x1 - lw - 48, by = f.y0 + 8, rowh = 18;
    cairo_set_source_rgba(cr, 1, 1, 1, 0.85);
    cairo_rectangle(cr, bx, by, lw + 40, rowh * p.series.size() + 8);
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 0.6, 0.6, 0.6);
    cairo_set_line_width(cr, 1);
    cairo_stroke(cr);
    for (size_t k = 0; k < p.series.size(); ++k) {
      const double* c = kColors[k % 8];
      double y = by + 4 + rowh * (k + 0.5);
      cairo_set_source_rgb(cr, c[0], c[1], c[2]);
      cairo_set_line_width(cr, 2);
      cairo_move_to(cr, bx + 6, y);
      cairo_line_to(cr, bx + 28, y);
      cairo_stroke(cr);
      cairo_set_source_rgb(cr, 0, 0, 0);
      text_at(cr, p.series[k].label, bx + 34, y, 0.0, 0.5);
    }
  });
}

void write_bar_plot(const std::string& path, const BarPlot& p) {
  if (p.values.empty()) throw Error(path + ": nothing to plot (no bars)");
  double yhi = 0;
  for (size_t i = 0; i < p.values.size(); ++i) {
    if (!std::isfinite(p.values[i])) throw Error(path + ": bar " + std::to_string(i) + " is NaN/Inf");
    yhi = std::max(yhi, p.values[i]);
  }
  if (yhi <= 0) yhi = 1;
  const double n = static_cast<double>(p.values.size());
  render(path, p.width, p.height, [&](cairo_t* cr) {
    Frame f = draw_axes(cr, p.width, p.height, p.title, p.xlabel, p.ylabel, -0.5, n - 0.5, 0, yhi * 1.05, true);
    cairo_set_source_rgb(cr, 0.12, 0.47, 0.71);
    const double bw = std::max(0.5, (f.px(1) - f.px(0)) * 0.85);
    for (size_t i = 0; i < p.values.size(); ++i) {
      double x = f.px(static_cast<double>(i)) - bw / 2, y = f.py(p.values[i]);
      cairo_rectangle(cr, x, y, bw, f.y1 - y);
    }
    cairo_fill(cr);
  });
}

}  // namespace codetalker::eval

namespace codetalker::eval {

void write_preference_plot(const std::string& path, const PreferencePlot& p) {
  if (p.bars.empty()) throw Error(path + ": nothing to plot (no comparisons)");
  for (size_t i = 0; i < p.bars.size(); ++i) {
    const PreferenceBar& b = p.bars[i];
    for (double v : {b.pct_a, b.ci_lo, b.ci_hi})
      if (!std::isfinite(v) || v < 0 || v > 100)
        throw Error(path + ": bar " + std::to_string(i) + " has a percentage outside 0..100");
  }
  const double row = 86, top = 56, left = 40, right = 40;
  const int h = static_cast<int>(top + row * static_cast<double>(p.bars.size()) + 44);
  render(path, p.width, std::max(h, 120), [&](cairo_t* cr) {
    cairo_set_source_rgb(cr, 1, 1, 1);
    cairo_paint(cr);
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, 16);
    cairo_set_source_rgb(cr, 0, 0, 0);
    text_at(cr, p.title, p.width / 2.0, 14, 0.5, 0.0);
    const double x0 = left, x1 = p.width - right;
    auto px = [&](double pct) { return x0 + pct / 100.0 * (x1 - x0); };
    const double* ca = kColors[2];
    const double* cb = kColors[4];
    for (size_t i = 0; i < p.bars.size(); ++i) {
      const PreferenceBar& b = p.bars[i];
      const double y = top + row * static_cast<double>(i), by = y + 20, bh = 30;
      cairo_set_font_size(cr, 13);
      cairo_set_source_rgb(cr, 0.15, 0.15, 0.15);
      std::string label = b.label;
      if (label.size() > 110) label = label.substr(0, 107) + "...";
      text_at(cr, label, x0, y + 2, 0.0, 0.0);
      cairo_set_source_rgb(cr, ca[0], ca[1], ca[2]);
      cairo_rectangle(cr, px(0), by, px(b.pct_a) - px(0), bh);
      cairo_fill(cr);
      cairo_set_source_rgb(cr, cb[0], cb[1], cb[2]);
      cairo_rectangle(cr, px(b.pct_a), by, px(100) - px(b.pct_a), bh);
      cairo_fill(cr);
      char buf[160];
      cairo_set_font_size(cr, 13);
      cairo_set_source_rgb(cr, 1, 1, 1);
      std::snprintf(buf, sizeof buf, "%s %.1f%%", b.name_a.c_str(), b.pct_a);
      text_at(cr, buf, px(0) + 6, by + bh / 2, 0.0, 0.5);
      std::snprintf(buf, sizeof buf, "%s %.1f%%", b.name_b.c_str(), 100 - b.pct_a);
      text_at(cr, buf, px(100) - 6, by + bh / 2, 1.0, 0.5);
      // A's interval below the bar, with a tick at the estimate
      cairo_set_source_rgb(cr, 0, 0, 0);
      cairo_set_line_width(cr, 1.5);
      const double ym = by + bh + 9;
      cairo_move_to(cr, px(b.ci_lo), ym);
      cairo_line_to(cr, px(b.ci_hi), ym);
      for (double v : {b.ci_lo, b.ci_hi}) {
        cairo_move_to(cr, px(v), ym - 4);
        cairo_line_to(cr, px(v), ym + 4);
      }
      cairo_stroke(cr);
      cairo_arc(cr, px(b.pct_a), ym, 3, 0, 2 * M_PI);
      cairo_fill(cr);
    }
    // 50 % line and the axis
    const double yend = top + row * static_cast<double>(p.bars.size());
    cairo_set_source_rgb(cr, 0.3, 0.3, 0.3);
    cairo_set_line_width(cr, 1);
    const double dash[] = {5, 4};
    cairo_set_dash(cr, dash, 2, 0);
    cairo_move_to(cr, px(50), top + 16);
    cairo_line_to(cr, px(50), yend);
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0);
    cairo_set_font_size(cr, 12);
    cairo_set_source_rgb(cr, 0, 0, 0);
    for (int t = 0; t <= 100; t += 25) {
      cairo_move_to(cr, px(t), yend);
      cairo_line_to(cr, px(t), yend + 5);
      cairo_stroke(cr);
      text_at(cr, std::to_string(t) + "%", px(t), yend + 8, 0.5, 0.0);
    }
  });
}

}  // namespace codetalker::eval
