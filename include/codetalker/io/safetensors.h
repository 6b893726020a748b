// safetensors files: an 8-byte little-endian header length, a JSON header
// {"name": {"dtype", "shape", "data_offsets": [begin, end]}, "__metadata__": {...}}
// and the tensor bytes. Offsets are validated (in range, non-overlapping, exact size).
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "codetalker/io/checkpoint.h"  // TensorMap

namespace codetalker::io {

struct Safetensors {
  TensorMap tensors;  // in file order (by data offset); arrays share the file buffer
  std::map<std::string, std::string> metadata;
};

Safetensors read_safetensors(const std::string& path);  // memory-mapped
Safetensors read_safetensors_bytes(const uint8_t* data, size_t size, const std::string& name);  // copies

// Atomic write; dtypes F16/BF16/F32/F64/I8..I64/U8..U64/BOOL. Names must be unique.
void write_safetensors(const std::string& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata = {});

}  // namespace codetalker::io
