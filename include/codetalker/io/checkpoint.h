// PyTorch checkpoints (torch.save zip format, torch >= 1.6) without LibTorch.
//
// Tensors become io::Arrays; tensors sharing a storage share one buffer (views
// with offset/strides). Only the globals torch.save emits for tensors,
// storages and parameters (plus argparse.Namespace, torch dtypes/devices and
// numpy scalars as inert values) are accepted; anything else is a FormatError.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "codetalker/io/array.h"
#include "codetalker/io/pickle.h"

namespace codetalker::io {

// Ordered (name, tensor) pairs, in the checkpoint's order.
using TensorMap = std::vector<std::pair<std::string, Array>>;

struct CheckpointOptions {
  // Where the tensor dict is: "" = auto (the top level, or its "state_dict" or
  // "model" entry when that is a dict holding tensors); otherwise this key of
  // the top-level dict (dots descend: "net.encoder").
  std::string key;
  bool strip_module_prefix = false;  // "module.x" -> "x" (DataParallel saves)
};

struct Checkpoint {
  pickle::ValuePtr root;  // the whole unpickled object; tensors are Kind::Array
  TensorMap tensors;      // every tensor in nested dicts/lists, keys joined with '.'
};

TensorMap read_checkpoint(const std::string& path, const CheckpointOptions& opts = {});
Checkpoint read_checkpoint_full(const std::string& path);
// In-memory variants (`name` labels errors); the data is copied.
TensorMap read_checkpoint_bytes(const uint8_t* data, size_t size, const std::string& name,
                                const CheckpointOptions& opts = {});
Checkpoint read_checkpoint_full_bytes(const uint8_t* data, size_t size, const std::string& name);

// The tensors found at `opts.key` (see CheckpointOptions) in an unpickled root.
TensorMap select_tensors(const pickle::Value& root, const std::string& name, const CheckpointOptions& opts = {});

// Writes a torch.save-compatible archive: {wrap_key: OrderedDict(tensors), **extras}
// or, with wrap_key "", the OrderedDict itself (extras must then be empty).
// Extras are (name, value) pairs of plain pickle values (ints, floats, str, ...).
void write_checkpoint(const std::string& path, const TensorMap& tensors,
                      const std::string& wrap_key = "state_dict",
                      const std::vector<std::pair<std::string, pickle::ValuePtr>>& extras = {});

}  // namespace codetalker::io
