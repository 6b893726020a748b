// NumPy .npy files (format versions 1.0, 2.0 and 3.0), read strictly and
// defensively: every header field is checked against the file size before
// anything is allocated. Malformed input raises FormatError naming the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/array.h"

namespace codetalker::io {

// Reads a whole .npy file into a native-endian, C-ordered heap array.
Array read_npy(const std::string& path);

// Decodes .npy bytes already in memory; `name` is used in error messages.
Array read_npy_bytes(const uint8_t* data, size_t size, const std::string& name);

// Like read_npy, but for little-endian C-ordered (aligned) data it returns an
// array pointing into a read-only memory map (no copy: for multi-GB files).
// Other layouts fall back to a converted copy.
Array map_npy(const std::string& path);

// Writes `a` as a little-endian, C-ordered .npy (version 1.0, or 2.0 when the
// header needs it), atomically. bfloat16 has no npy dtype and is refused.
void write_npy(const std::string& path, const Array& a);

// The bytes write_npy would write (useful for .npz members and tests).
std::vector<uint8_t> npy_bytes(const Array& a);

}  // namespace codetalker::io
