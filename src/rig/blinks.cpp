#include "codetalker/rig/blinks.h"

#include <algorithm>
#include <random>

#include "codetalker/io/error.h"
#include "codetalker/rig/arkit.h"

namespace codetalker::rig {

namespace {

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// Eyelid closure (0 open, 1 closed) `t` seconds into a blink lasting `d`.
double closure(double t, double d) {
  const double close = 0.3 * d, hold = 0.1 * d, open = 0.6 * d;
  if (t < 0 || t > d) return 0;
  if (t < close) return smoothstep(t / close);
  if (t < close + hold) return 1;
  return 1 - smoothstep((t - close - hold) / open);
}

}  // namespace

int64_t add_blinks(Solution& s, double fps, const BlinkOptions& o) {
  const ArkitMapping map = map_to_arkit(s.names);
  const std::vector<std::string>& arkit = arkit_names();
  std::vector<size_t> eyes;
  for (size_t k = 0; k < map.arkit.size(); ++k)
    if (map.arkit[k] >= 0 && (arkit[static_cast<size_t>(map.arkit[k])] == "eyeBlinkLeft" ||
                              arkit[static_cast<size_t>(map.arkit[k])] == "eyeBlinkRight"))
      eyes.push_back(k);
  if (eyes.empty()) throw Error("blinks: the rig has no eyeBlinkLeft/eyeBlinkRight target");
  if (!(fps > 0) || !(o.per_minute > 0) || !(o.min_seconds > 0) || o.max_seconds < o.min_seconds)
    throw Error("blinks: fps, rate and durations must be positive");
  std::mt19937_64 rng(o.seed);
  const double mean = 60.0 / o.per_minute;
  std::gamma_distribution<double> interval(2.0, mean / 2.0);
  std::uniform_real_distribution<double> duration(o.min_seconds, o.max_seconds);
  const double clip = double(s.num_frames) / fps;
  const size_t K = s.names.size();
  int64_t blinks = 0;
  for (double start = std::max(0.5, interval(rng)); start < clip; start += std::max(0.5, interval(rng))) {
    const double d = duration(rng);
    const auto first = static_cast<int64_t>(start * fps), last = std::min(s.num_frames - 1, static_cast<int64_t>((start + d) * fps) + 1);
    for (int64_t t = first; t <= last; ++t) {
      const auto c = static_cast<float>(closure(double(t) / fps - start, d));
      for (size_t k : eyes) {
        float& w = s.weights[static_cast<size_t>(t) * K + k];
        w = std::max(w, c);
      }
    }
    ++blinks;
  }
  return blinks;
}

}  // namespace codetalker::rig
