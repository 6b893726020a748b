#include "codetalker/io/array.h"

#include <cstring>
#include <sstream>

#include "codetalker/io/error.h"

namespace codetalker::io {

size_t dtype_size(DType t) {
  switch (t) {
    case DType::Bool: case DType::U8: case DType::I8: return 1;
    case DType::U16: case DType::I16: case DType::F16: case DType::BF16: return 2;
    case DType::U32: case DType::I32: case DType::F32: return 4;
    case DType::U64: case DType::I64: case DType::F64: return 8;
  }
  return 1;
}

const char* dtype_name(DType t) {
  switch (t) {
    case DType::Bool: return "bool";
    case DType::U8: return "uint8";
    case DType::I8: return "int8";
    case DType::U16: return "uint16";
    case DType::I16: return "int16";
    case DType::U32: return "uint32";
    case DType::I32: return "int32";
    case DType::U64: return "uint64";
    case DType::I64: return "int64";
    case DType::F16: return "float16";
    case DType::BF16: return "bfloat16";
    case DType::F32: return "float32";
    case DType::F64: return "float64";
  }
  return "?";
}

bool dtype_is_float(DType t) {
  return t == DType::F16 || t == DType::BF16 || t == DType::F32 || t == DType::F64;
}

std::vector<int64_t> contiguous_strides(const std::vector<int64_t>& shape) {
  std::vector<int64_t> s(shape.size());
  int64_t acc = 1;
  for (size_t i = shape.size(); i-- > 0;) {
    s[i] = acc;
    acc *= shape[i];
  }
  return s;
}

static std::shared_ptr<uint8_t> alloc_bytes(size_t n) {
  // operator new keeps this exception-safe and zeroing keeps results deterministic.
  std::shared_ptr<uint8_t> p(new uint8_t[n ? n : 1](), std::default_delete<uint8_t[]>());
  return p;
}

Array Array::zeros(DType dtype, std::vector<int64_t> shape) {
  Array a;
  a.dtype = dtype;
  for (int64_t d : shape)
    if (d < 0) throw Error("negative dimension in array shape");
  a.shape = std::move(shape);
  a.strides = contiguous_strides(a.shape);
  a.storage_bytes = a.nbytes();
  a.data = alloc_bytes(a.storage_bytes);
  return a;
}

int64_t Array::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

bool Array::is_contiguous() const {
  if (strides.size() != shape.size()) return false;
  int64_t acc = 1;
  for (size_t i = shape.size(); i-- > 0;) {
    if (shape[i] != 1 && strides[i] != acc) return false;
    acc *= shape[i];
  }
  return true;
}

std::string Array::shape_str() const {
  std::ostringstream os;
  os << '(';
  for (size_t i = 0; i < shape.size(); ++i) os << (i ? ", " : "") << shape[i];
  if (shape.size() == 1) os << ',';
  os << ')';
  return os.str();
}

static double load_as_double(DType t, const uint8_t* p) {
  switch (t) {
    case DType::Bool: return *p ? 1.0 : 0.0;
    case DType::U8: return *p;
    case DType::I8: return static_cast<int8_t>(*p);
#define CT_LOAD(TY) { TY v; std::memcpy(&v, p, sizeof v); return static_cast<double>(v); }
    case DType::U16: CT_LOAD(uint16_t)
    case DType::I16: CT_LOAD(int16_t)
    case DType::U32: CT_LOAD(uint32_t)
    case DType::I32: CT_LOAD(int32_t)
    case DType::U64: CT_LOAD(uint64_t)
    case DType::I64: CT_LOAD(int64_t)
    case DType::F32: CT_LOAD(float)
    case DType::F64: CT_LOAD(double)
#undef CT_LOAD
    case DType::F16: { uint16_t v; std::memcpy(&v, p, 2); return half_to_float(v); }
    case DType::BF16: { uint16_t v; std::memcpy(&v, p, 2); return bfloat16_to_float(v); }
  }
  return 0.0;
}

static void store_from_double(DType t, uint8_t* p, double x) {
  switch (t) {
    case DType::Bool: *p = x != 0.0; return;
    case DType::U8: *p = static_cast<uint8_t>(x); return;
    case DType::I8: *p = static_cast<uint8_t>(static_cast<int8_t>(x)); return;
#define CT_STORE(TY) { TY v = static_cast<TY>(x); std::memcpy(p, &v, sizeof v); return; }
    case DType::U16: CT_STORE(uint16_t)
    case DType::I16: CT_STORE(int16_t)
    case DType::U32: CT_STORE(uint32_t)
    case DType::I32: CT_STORE(int32_t)
    case DType::U64: CT_STORE(uint64_t)
    case DType::I64: CT_STORE(int64_t)
    case DType::F32: CT_STORE(float)
    case DType::F64: CT_STORE(double)
#undef CT_STORE
    case DType::F16: { uint16_t v = float_to_half(static_cast<float>(x)); std::memcpy(p, &v, 2); return; }
    case DType::BF16: { uint16_t v = float_to_bfloat16(static_cast<float>(x)); std::memcpy(p, &v, 2); return; }
  }
}

// Byte offset (from the storage start) of logical element `flat`.
static int64_t element_offset(const Array& a, int64_t flat) {
  int64_t off = a.offset;
  for (size_t i = a.shape.size(); i-- > 0;) {
    int64_t d = a.shape[i];
    if (d == 0) return off;
    off += (flat % d) * a.strides[i];
    flat /= d;
  }
  return off;
}

double Array::at(int64_t flat_index) const {
  if (flat_index < 0 || flat_index >= numel()) throw Error("array index out of range");
  const size_t es = dtype_size(dtype);
  return load_as_double(dtype, data.get() + element_offset(*this, flat_index) * static_cast<int64_t>(es));
}

Array Array::contiguous() const {
  if (is_contiguous()) return *this;
  Array out = zeros(dtype, shape);
  const size_t es = dtype_size(dtype);
  const int64_t n = numel();
  for (int64_t i = 0; i < n; ++i)
    std::memcpy(out.mutable_bytes() + i * es, data.get() + element_offset(*this, i) * static_cast<int64_t>(es), es);
  return out;
}

std::vector<double> Array::to_doubles() const {
  const int64_t n = numel();
  std::vector<double> v(static_cast<size_t>(n));
  Array c = contiguous();
  const size_t es = dtype_size(dtype);
  for (int64_t i = 0; i < n; ++i) v[i] = load_as_double(dtype, c.bytes() + i * es);
  return v;
}

std::vector<float> Array::to_floats() const {
  if (dtype == DType::F32) {
    Array c = contiguous();
    return std::vector<float>(c.ptr<float>(), c.ptr<float>() + c.numel());
  }
  std::vector<double> d = to_doubles();
  return std::vector<float>(d.begin(), d.end());
}

Array Array::astype(DType to) const {
  Array c = contiguous();
  if (to == dtype) return c;
  Array out = zeros(to, shape);
  const size_t es = dtype_size(dtype), eo = dtype_size(to);
  const int64_t n = numel();
  for (int64_t i = 0; i < n; ++i)
    store_from_double(to, out.mutable_bytes() + i * eo, load_as_double(dtype, c.bytes() + i * es));
  return out;
}

Array Array::from_doubles(const std::vector<double>& values, std::vector<int64_t> shape, DType dtype) {
  Array out = zeros(dtype, std::move(shape));
  if (static_cast<size_t>(out.numel()) != values.size()) throw Error("from_doubles: value count does not match shape");
  const size_t es = dtype_size(dtype);
  for (size_t i = 0; i < values.size(); ++i) store_from_double(dtype, out.mutable_bytes() + i * es, values[i]);
  return out;
}

Array Array::from_floats(const std::vector<float>& values, std::vector<int64_t> shape) {
  Array out = zeros(DType::F32, std::move(shape));
  if (static_cast<size_t>(out.numel()) != values.size()) throw Error("from_floats: value count does not match shape");
  std::memcpy(out.mutable_bytes(), values.data(), values.size() * sizeof(float));
  return out;
}

float half_to_float(uint16_t h) {
  const uint32_t sign = (h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1f, mant = h & 0x3ffu, bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal: normalise
      exp = 127 - 15 + 1;
      while (!(mant & 0x400u)) { mant <<= 1; --exp; }
      mant &= 0x3ffu;
      bits = sign | (exp << 23) | (mant << 13);
    }
  } else if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_half(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint16_t sign = static_cast<uint16_t>((x >> 16) & 0x8000u);
  const uint32_t absx = x & 0x7fffffffu;
  if (absx >= 0x7f800000u) return sign | 0x7c00u | (absx > 0x7f800000u ? 0x200u : 0u);
  if (absx >= 0x477ff000u) return sign | 0x7c00u;  // overflow to inf
  if (absx < 0x38800000u) {                       // subnormal or zero in half
    if (absx < 0x33000000u) return sign;
    const uint32_t e = absx >> 23, m = (absx & 0x7fffffu) | 0x800000u;
    const uint32_t shift = 126 - e;  // value / 2^-24, the half subnormal unit
    const uint32_t rem = m & ((1u << shift) - 1), half = 1u << (shift - 1);
    uint32_t r = m >> shift;
    if (rem > half || (rem == half && (r & 1u))) ++r;
    return sign | static_cast<uint16_t>(r);
  }
  uint32_t r = absx - 0x38000000u;  // rebias exponent
  const uint32_t rem = r & 0x1fffu;
  r >>= 13;
  if (rem > 0x1000u || (rem == 0x1000u && (r & 1u))) ++r;
  return sign | static_cast<uint16_t>(r);
}

float bfloat16_to_float(uint16_t b) {
  uint32_t bits = static_cast<uint32_t>(b) << 16;
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_bfloat16(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  if ((x & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((x >> 16) | 0x40u);
  x += 0x7fffu + ((x >> 16) & 1u);
  return static_cast<uint16_t>(x >> 16);
}

}  // namespace codetalker::io
