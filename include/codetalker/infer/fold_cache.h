// On-disk cache of the folded feedback matrix (issue 21). Folding vertice_map ∘
// vertice_map_reverse (engine.h folded_feedback) costs 31.6 GFLOP for VOCASET and 147 GFLOP
// for BIWI — 0.5 s and 1 s of every start on 2 cores — for a 4 MB result. The cache keeps
// that result under the XXH3-128 hash of everything it is computed from (the four tensors'
// bytes, shapes and dtype, the block size and this format's version): a changed checkpoint
// gets another key, so it can never be served a stale entry.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>
#include <utility>

#include "codetalker/models/codetalker.h"

namespace codetalker::infer {

// $CODETALKER_CACHE_DIR when set ("off" or empty: no cache), else $XDG_CACHE_HOME/codetalker,
// else $HOME/.cache/codetalker; "" when none of them is set.
std::string default_cache_dir();

// 32 hex digits: the content key of the model's fold (see above).
std::string fold_cache_key(CodeTalker& model);

// folded_feedback(model) through the cache folder `dir` ("" = always computed, nothing
// written). An entry that is missing, truncated, of another key or shape, or whose payload
// fails its own hash is computed and (re)written whole (temporary + rename); a folder that
// cannot be written is not an error (the fold is then computed at every start). Weights that
// are not float32 on the CPU are never cached.
std::pair<at::Tensor, at::Tensor> cached_folded_feedback(CodeTalker& model, const std::string& dir);

}  // namespace codetalker::infer
