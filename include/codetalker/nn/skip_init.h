// Constructing a model whose every parameter and buffer a checkpoint will overwrite (a strict
// load): the random initialisation the modules' constructors run (uniform_, normal_, random_ and
// the other in-place samplers, as torch::nn::init and torch::randn call them) is skipped, so
// parameters stay as allocated (torch::empty, untouched pages) until the checkpoint fills them.
// Deterministic construction work (zeros, ones, masks) still runs, except where a module asks
// active() to skip computing a persistent buffer the load fills as well (the sinusoid table of
// nn::PositionalEncoding, 2 × 20 MB and ~0.2 s each for stage I). Thread-local, scoped;
// training from scratch never uses it.
#pragma once

#include <c10/core/impl/LocalDispatchKeySet.h>

namespace codetalker {

class SkipRandomInit {
 public:
  SkipRandomInit();
  SkipRandomInit(const SkipRandomInit&) = delete;
  SkipRandomInit& operator=(const SkipRandomInit&) = delete;
  // Whether this thread is inside one.
  static bool active();

 private:
  c10::impl::IncludeDispatchKeyGuard guard_;
};

}  // namespace codetalker
