// Constructing a model whose every parameter and buffer a checkpoint will overwrite (a strict
// load): the random initialisation the modules' constructors run (uniform_, normal_, random_ and
// the other in-place samplers, as torch::nn::init and torch::randn call them) is skipped, so
// parameters stay as allocated (torch::empty, untouched pages) until the checkpoint fills them.
// Deterministic construction work (zeros, ones, positional encodings, masks) still runs.
// Thread-local, scoped; training from scratch never uses it.
#pragma once

#include <c10/core/impl/LocalDispatchKeySet.h>

namespace codetalker {

class SkipRandomInit {
 public:
  SkipRandomInit();
  SkipRandomInit(const SkipRandomInit&) = delete;
  SkipRandomInit& operator=(const SkipRandomInit&) = delete;

 private:
  c10::impl::IncludeDispatchKeyGuard guard_;
};

}  // namespace codetalker
