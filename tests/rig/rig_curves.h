// Known weight curves for the rig tests: smooth, with stretches at 0 and at 1, every target
// moving at once, and the frames they make on a rig.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "codetalker/rig.h"

namespace codetalker::test {

// T x K weights, row-major: per target a sine of its own period (40-90 frames) and phase
// around 0.5 with amplitude 0.8, clipped to [0, 1] and eased (smoothstep), so each curve is C1
// and dwells at 0 and at 1.
inline std::vector<float> known_weight_curves(int64_t T, int64_t K) {
  std::vector<float> w(static_cast<size_t>(T * K));
  for (int64_t k = 0; k < K; ++k) {
    const double period = 40.0 + double((k * 37) % 51), phase = 0.7 * double(k);
    for (int64_t t = 0; t < T; ++t) {
      const double s = std::clamp(0.5 + 0.8 * std::sin(2 * M_PI * double(t) / period + phase), 0.0, 1.0);
      w[static_cast<size_t>(t * K + k)] = static_cast<float>(s * s * (3 - 2 * s));
    }
  }
  return w;
}

// The frames (T x V*3) those weights pose on `rig`.
inline std::vector<float> frames_of(const rig::Rig& rig, const std::vector<float>& weights, int64_t T) {
  const int64_t K = rig.num_targets(), W = rig.num_vertices() * 3;
  std::vector<float> frames(static_cast<size_t>(T * W));
  for (int64_t t = 0; t < T; ++t) {
    const std::vector<float> p = rig.pose(weights.data() + t * K);
    std::copy(p.begin(), p.end(), frames.begin() + t * W);
  }
  return frames;
}

}  // namespace codetalker::test
