// What the engine's weights (engine_weights.cpp) and its loop state (decoder_state.cpp) share.
#pragma once

#include <torch/nn/modules/conv.h>

#include "codetalker/models/codetalker.h"

namespace codetalker::infer {

// The stage-I expander's first conv (Error when the decoder has another layout).
torch::nn::Conv1d expander_conv(CodeTalker& m);
// Its k5 taps stacked: rows k·D.. = tap k, (5·D, D).
at::Tensor conv_taps(const torch::nn::Conv1d& conv, int64_t D);

}  // namespace codetalker::infer
