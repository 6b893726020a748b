// Natural blinks on a solved clip's eyeBlink targets: speech-driven models (VOCASET/BIWI
// training data) move the eyes little, and an avatar that never blinks stares.
#pragma once

#include <cstdint>

#include "codetalker/rig.h"

namespace codetalker::rig {

struct BlinkOptions {
  uint64_t seed = 1;
  double per_minute = 17;  // spontaneous blink rate at rest (Bentivoglio et al. 1997: 17/min)
  double min_seconds = 0.2, max_seconds = 0.4;  // whole blink (close, hold, open; 100-400 ms)
};

// Adds blinks to the targets that map to ARKit's eyeBlinkLeft/eyeBlinkRight (both eyes
// together): intervals gamma-distributed (shape 2) around 60/per_minute seconds, at least
// 0.5 s apart; each blink closes in 30 % of its duration, holds 10 %, opens in 60 %; a weight
// becomes max(solved, blink). Deterministic for a seed. Returns the number of blinks; throws
// Error when the rig has no eyeBlink target.
int64_t add_blinks(Solution& solution, double fps, const BlinkOptions& options = {});

}  // namespace codetalker::rig
