// How stage II runs (codetalker/infer/engine.h has the algorithms): one enum and one
// name/parse pair shared by the library, the CLI, the C API and the Python module.
#pragma once

#include <string>

#include "codetalker/io/error.h"

namespace codetalker {

// Exact = the released algorithm's outputs with the redundant work removed (default);
// Window = the stage-I decoder sees the last `window` frames inside the loop (linear time,
// approximate); Cached = like Window, each frame decoded once against cached keys/values of
// the last `window` frames (constant work per frame, fastest, approximate); Reference = the
// released algorithm as written (slow, for checks).
enum class EngineMode { Exact, Window, Cached, Reference };

inline const char* engine_mode_name(EngineMode m) {
  switch (m) {
    case EngineMode::Exact: return "exact";
    case EngineMode::Window: return "window";
    case EngineMode::Cached: return "cached";
    case EngineMode::Reference: return "reference";
  }
  return "?";
}

// "exact" | "window" | "cached" | "reference"; anything else → Error listing them.
inline EngineMode parse_engine_mode(const std::string& name) {
  for (EngineMode m : {EngineMode::Exact, EngineMode::Window, EngineMode::Cached, EngineMode::Reference})
    if (name == engine_mode_name(m)) return m;
  throw Error("unknown engine mode '" + name + "' (exact, window, cached or reference)");
}

}  // namespace codetalker
