// A dense n-d array of plain numbers: what npy files, pickled numpy arrays and
// checkpoint tensors decode to. Kept free of LibTorch so the format readers are
// cheap to build and to fuzz; models convert with to_tensor()/from_tensor().
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace codetalker::io {

enum class DType : uint8_t { Bool, U8, I8, U16, I16, U32, I32, U64, I64, F16, BF16, F32, F64 };

size_t dtype_size(DType t);
const char* dtype_name(DType t);  // numpy-style: "float32", "int64", "bool", "bfloat16", ...
bool dtype_is_float(DType t);

// Elements live in native byte order. `data` points at the storage start and
// keeps the storage (heap buffer or memory map) alive; `offset` and `strides`
// are in elements, as in PyTorch. Arrays made by the readers are contiguous
// unless they come from a checkpoint view.
struct Array {
  DType dtype = DType::F32;
  std::vector<int64_t> shape;
  std::vector<int64_t> strides;  // same length as shape
  int64_t offset = 0;
  std::shared_ptr<const uint8_t> data;
  size_t storage_bytes = 0;

  // A zero-filled contiguous array.
  static Array zeros(DType dtype, std::vector<int64_t> shape);
  // A contiguous array copied from `values` (converted to `dtype`).
  static Array from_doubles(const std::vector<double>& values, std::vector<int64_t> shape,
                            DType dtype = DType::F64);
  static Array from_floats(const std::vector<float>& values, std::vector<int64_t> shape);

  int64_t numel() const;
  int64_t ndim() const { return static_cast<int64_t>(shape.size()); }
  size_t nbytes() const { return static_cast<size_t>(numel()) * dtype_size(dtype); }
  bool is_contiguous() const;
  std::string shape_str() const;  // "(50, 3)"

  // Pointer to element 0 (after offset). Only meaningful raw when contiguous.
  const uint8_t* bytes() const { return data.get() + offset * static_cast<int64_t>(dtype_size(dtype)); }
  template <typename T>
  const T* ptr() const { return reinterpret_cast<const T*>(bytes()); }
  // Writable pointer: only for arrays this process allocated (zeros/from_*).
  uint8_t* mutable_bytes() const { return const_cast<uint8_t*>(bytes()); }

  // A contiguous copy (or *this when already contiguous).
  Array contiguous() const;
  // Element i of the logical (C-order) sequence, converted to double.
  double at(int64_t flat_index) const;
  // All elements in C order, converted.
  std::vector<double> to_doubles() const;
  std::vector<float> to_floats() const;
  // A contiguous copy converted to another dtype.
  Array astype(DType to) const;
};

std::vector<int64_t> contiguous_strides(const std::vector<int64_t>& shape);

// IEEE half / bfloat16 conversions (round to nearest even).
float half_to_float(uint16_t h);
uint16_t float_to_half(float f);
float bfloat16_to_float(uint16_t b);
uint16_t float_to_bfloat16(float f);

}  // namespace codetalker::io
