// Between LibTorch modules and the named arrays of checkpoint files.
#pragma once

#include <torch/nn/module.h>

#include <string>
#include <utility>
#include <vector>

#include "codetalker/io/array.h"

namespace codetalker {

using NamedArrays = std::vector<std::pair<std::string, io::Array>>;

torch::Tensor to_tensor(const io::Array& a);    // copies
io::Array from_tensor(const torch::Tensor& t);  // copies (contiguous, CPU)

// Parameters and buffers in PyTorch's state_dict() order (per module: own
// parameters, own buffers, then children), names joined with '.'.
std::vector<std::pair<std::string, torch::Tensor>> module_state(const torch::nn::Module& m);
NamedArrays state_dict(const torch::nn::Module& m, const std::string& prefix = "");

struct LoadOptions {
  std::string prefix;                        // take only keys under this prefix, stripping it
  std::vector<std::string> ignore_prefixes;  // model keys allowed to be missing (e.g. a frozen part)
  bool strict = true;                        // missing/unexpected keys are errors
  // Parameters and buffers take the arrays' own buffers (no copy) where the dtype matches, the
  // array is contiguous and 64-byte aligned (torch.save's stored entries are): a checkpoint read
  // with read_state_dict_file is a private copy-on-write mapping, so the module owns its values
  // as with a copy, but the file must not be rewritten in place while the module lives (replace
  // it by rename, as codetalker's writers do). Only for arrays no one else writes or loads again.
  bool share_buffers = false;
};

// Copies matching arrays into the module's parameters and buffers. Errors name
// `source` and the first offending key: missing, unexpected, shape or dtype mismatch.
void load_state_dict(torch::nn::Module& m, const NamedArrays& arrays, const std::string& source,
                     const LoadOptions& opts = {});

}  // namespace codetalker

namespace codetalker {

// Tensors of a torch.save checkpoint (`{'state_dict': …}` or a plain dict), in file order.
NamedArrays read_state_dict_file(const std::string& path);
// Writes `{'state_dict': arrays}` (or a plain dict when wrap_key is empty) in
// torch.save's zip format, atomically.
void write_state_dict_file(const std::string& path, const NamedArrays& arrays,
                           const std::string& wrap_key = "state_dict");

}  // namespace codetalker
