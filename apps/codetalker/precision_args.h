// --no-bf16 / --int8: cached mode's reduced-precision products (AnimatorOptions::bf16_products,
// int8_weights; docs/INFERENCE.md states what each costs in accuracy), for every command that
// runs the cached engine.
#pragma once

#include <CLI/CLI.hpp>

#include "codetalker/codetalker.h"

namespace codetalker::cli {

inline constexpr const char* kNoBf16Help =
    "Cached mode and streams: float32 speech-encoder and final-decode products (default: bfloat16 where the CPU "
    "has AVX512-BF16)";
inline constexpr const char* kBf16Help =
    "Cached mode: bfloat16 speech-encoder and final-decode products where the CPU has AVX512-BF16 (making the "
    "copies costs ~1 s at load: it pays off on long clips, so one-clip predict leaves it off by default)";
inline constexpr const char* kInt8Help =
    "Cached mode and streams: the per-frame loop reads its weights as int8 with a scale per row (a quarter of "
    "float32's bytes) instead of half precision";

struct PrecisionArgs {
  // bf16_default: whether the command uses bfloat16 products unless told otherwise (--no-bf16),
  // or only when asked (--bf16).
  explicit PrecisionArgs(bool bf16_default = true) : bf16(bf16_default) {}
  bool bf16, int8 = false;
  void add_to(CLI::App& sub) {
    if (bf16)
      sub.add_flag("--no-bf16", [this](int64_t) { bf16 = false; }, kNoBf16Help);
    else
      sub.add_flag("--bf16", bf16, kBf16Help);
    sub.add_flag("--int8", int8, kInt8Help);
  }
  void apply(AnimatorOptions& o) const {
    o.bf16_products = bf16;
    o.int8_weights = int8;
  }
};

}  // namespace codetalker::cli
