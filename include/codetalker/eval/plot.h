// Small line and bar plots drawn with cairo (PNG or SVG by the file
// extension), written atomically. Axis ticks, labels and a legend use cairo's
// toy font API.
#pragma once

#include <string>
#include <vector>

namespace codetalker::eval {

struct Series {
  std::string label;
  std::vector<double> x, y;  // same length
};

struct LinePlot {
  std::string title, xlabel, ylabel;
  std::vector<Series> series;
  int width = 960, height = 540;
};

struct BarPlot {
  std::string title, xlabel, ylabel;
  std::vector<double> values;  // one bar per index 0..n-1
  int width = 960, height = 540;
};

// One horizontal bar per comparison split at the preference for A (percent,
// 0..100): A's share from the left, B's from the right, A's confidence
// interval as a whisker at the split and a dashed line at 50 % (the user
// study chart).
struct PreferenceBar {
  std::string label;           // drawn above the bar (e.g. the question)
  std::string name_a, name_b;  // methods
  double pct_a = 50, ci_lo = 0, ci_hi = 100;  // percent for A
};
struct PreferencePlot {
  std::string title;
  std::vector<PreferenceBar> bars;
  int width = 960;  // height follows from the number of bars
};

// `path` must end in .png or .svg (any case); anything else is an Error.
void write_preference_plot(const std::string& path, const PreferencePlot& plot);
void write_line_plot(const std::string& path, const LinePlot& plot);
void write_bar_plot(const std::string& path, const BarPlot& plot);

// "Nice" tick positions covering [lo, hi] (about `target` of them).
std::vector<double> nice_ticks(double lo, double hi, int target = 6);

}  // namespace codetalker::eval
