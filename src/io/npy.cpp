#include "codetalker/io/npy.h"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <limits>
#include <set>
#include <utility>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/reading.h"

namespace codetalker::io {

namespace {

constexpr bool kHostLittle = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicLen = 6;
constexpr int kMaxDepth = 32;  // nesting limit for the header literal

// ---- A small, strict parser for the Python literal in the npy header. ----

struct PyValue {
  enum Kind { Str, Bool, Int, Tuple, List, Dict, None } kind = None;
  std::string str;
  bool boolean = false;
  int64_t integer = 0;
  std::vector<PyValue> items;                          // Tuple, List
  std::vector<std::pair<std::string, PyValue>> dict;  // Dict (string keys only)
  std::string text;                                    // source text, for messages
};

class LiteralParser {
 public:
  LiteralParser(const char* begin, const char* end, const std::string& name)
      : p_(begin), begin_(begin), end_(end), name_(name) {}

  PyValue parse_top() {
    PyValue v = value(0);
    skip_space();
    if (p_ != end_) fail("unexpected text after the header dictionary");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw FormatError(name_, "bad npy header: " + what + " (at offset " + std::to_string(p_ - begin_) + ")");
  }
  void skip_space() {
    while (p_ != end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\n' || *p_ == '\r')) ++p_;
  }
  bool accept(char c) {
    skip_space();
    if (p_ != end_ && *p_ == c) { ++p_; return true; }
    return false;
  }
  bool accept_word(const char* w) {
    const size_t n = std::strlen(w);
    if (static_cast<size_t>(end_ - p_) < n || std::memcmp(p_, w, n) != 0) return false;
    const char* after = p_ + n;
    if (after != end_ && (std::isalnum(static_cast<unsigned char>(*after)) || *after == '_')) return false;
    p_ = after;
    return true;
  }

  PyValue value(int depth) {
    if (depth > kMaxDepth) fail("nesting too deep");
    skip_space();
    if (p_ == end_) fail("unexpected end of header");
    const char* start = p_;
    PyValue v;
    const char c = *p_;
    if (c == '\'' || c == '"' || ((c == 'u' || c == 'b') && p_ + 1 != end_ && (p_[1] == '\'' || p_[1] == '"'))) {
      if (c == 'u' || c == 'b') ++p_;
      v.kind = PyValue::Str;
      v.str = string_lit();
    } else if (c == '{') {
      ++p_;
      v.kind = PyValue::Dict;
      std::set<std::string> seen;
      while (!accept('}')) {
        PyValue key = value(depth + 1);
        if (key.kind != PyValue::Str) fail("dictionary key is not a string: " + key.text);
        if (!accept(':')) fail("expected ':' after key '" + key.str + "'");
        PyValue val = value(depth + 1);
        if (!seen.insert(key.str).second) fail("duplicate key '" + key.str + "'");
        v.dict.emplace_back(key.str, std::move(val));
        if (accept('}')) break;
        if (!accept(',')) fail("expected ',' or '}' in dictionary");
      }
    } else if (c == '(' || c == '[') {
      const char close = c == '(' ? ')' : ']';
      ++p_;
      std::vector<PyValue> items;
      bool comma = false;
      while (!accept(close)) {
        items.push_back(value(depth + 1));
        if (accept(close)) break;
        if (!accept(',')) fail(std::string("expected ',' or '") + close + "'");
        comma = true;
      }
      if (c == '(' && items.size() == 1 && !comma) {
        v = std::move(items[0]);  // "(5)" is just 5, as in Python
      } else {
        v.kind = c == '(' ? PyValue::Tuple : PyValue::List;
        v.items = std::move(items);
      }
    } else if (c == '-' || c == '+' || (c >= '0' && c <= '9')) {
      v.kind = PyValue::Int;
      v.integer = int_lit();
    } else if (accept_word("True")) {
      v.kind = PyValue::Bool;
      v.boolean = true;
    } else if (accept_word("False")) {
      v.kind = PyValue::Bool;
    } else if (accept_word("None")) {
      v.kind = PyValue::None;
    } else {
      fail(std::string("unexpected character '") + c + "'");
    }
    const size_t len = static_cast<size_t>(p_ - start);
    v.text = len > 80 ? std::string(start, 77) + "..." : std::string(start, len);
    return v;
  }

  std::string string_lit() {
    const char q = *p_++;
    std::string s;
    while (true) {
      if (p_ == end_ || *p_ == '\n') fail("unterminated string");
      char ch = *p_++;
      if (ch == q) break;
      if (ch == '\\') {
        if (p_ == end_) fail("unterminated string");
        ch = *p_++;
        switch (ch) {
          case 'n': s += '\n'; break;
          case 't': s += '\t'; break;
          case 'r': s += '\r'; break;
          case '0': s += '\0'; break;
          case '\\': case '\'': case '"': s += ch; break;
          default: s += '\\'; s += ch; break;
        }
      } else {
        s += ch;
      }
    }
    return s;
  }

  int64_t int_lit() {
    bool neg = false;
    if (*p_ == '-' || *p_ == '+') neg = *p_++ == '-';
    if (p_ == end_ || !(*p_ >= '0' && *p_ <= '9')) fail("expected digits");
    uint64_t v = 0;
    while (p_ != end_ && *p_ >= '0' && *p_ <= '9') {
      const uint64_t d = static_cast<uint64_t>(*p_ - '0');
      if (v > (static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) - d) / 10) fail("integer too large");
      v = v * 10 + d;
      ++p_;
    }
    if (p_ != end_ && (*p_ == 'L' || *p_ == 'l')) ++p_;  // Python 2 long suffix
    if (p_ != end_ && (std::isalnum(static_cast<unsigned char>(*p_)) || *p_ == '.' || *p_ == '_'))
      fail("unsupported number literal");
    return neg ? -static_cast<int64_t>(v) : static_cast<int64_t>(v);
  }

  const char* p_;
  const char* begin_;
  const char* end_;
  const std::string& name_;
};

// ---- Header layout ----

struct NpyHeader {
  DType dtype = DType::F32;
  bool swap = false;     // data byte order differs from the host's
  bool fortran = false;  // data stored in Fortran (column-major) order
  std::vector<int64_t> shape;
  uint64_t data_offset = 0;
  uint64_t data_bytes = 0;
};

bool parse_descr(const std::string& d, DType* dtype, bool* swap) {
  if (d.size() < 3) return false;
  const char order = d[0];
  if (order != '<' && order != '>' && order != '|' && order != '=') return false;
  const std::string code = d.substr(1);
  static const std::pair<const char*, DType> table[] = {
      {"b1", DType::Bool}, {"u1", DType::U8},  {"i1", DType::I8},  {"u2", DType::U16}, {"i2", DType::I16},
      {"u4", DType::U32},  {"i4", DType::I32}, {"u8", DType::U64}, {"i8", DType::I64}, {"f2", DType::F16},
      {"f4", DType::F32},  {"f8", DType::F64}};
  for (const auto& e : table) {
    if (code == e.first) {
      *dtype = e.second;
      const bool file_little = order == '<' || ((order == '|' || order == '=') && kHostLittle);
      *swap = dtype_size(e.second) > 1 && file_little != kHostLittle;
      return true;
    }
  }
  return false;
}

uint32_t load_le32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | static_cast<uint32_t>(p[1]) << 8 | static_cast<uint32_t>(p[2]) << 16 |
         static_cast<uint32_t>(p[3]) << 24;
}

NpyHeader parse_header(const uint8_t* d, size_t n, const std::string& name) {
  if (n < 10) throw FormatError(name, "too short to be an npy file (" + std::to_string(n) + " bytes)");
  if (std::memcmp(d, kMagic, kMagicLen) != 0) throw FormatError(name, "not an npy file (bad magic)");
  const int major = d[6], minor = d[7];
  if ((major != 1 && major != 2 && major != 3) || minor != 0)
    throw FormatError(name, "unsupported npy format version " + std::to_string(major) + "." + std::to_string(minor));
  uint64_t prefix, hlen;
  if (major == 1) {
    prefix = 10;
    hlen = static_cast<uint64_t>(d[8]) | static_cast<uint64_t>(d[9]) << 8;
  } else {
    if (n < 12) throw FormatError(name, "too short to be an npy file (" + std::to_string(n) + " bytes)");
    prefix = 12;
    hlen = load_le32(d + 8);
  }
  if (hlen > n - prefix)
    throw FormatError(name, "npy header length " + std::to_string(hlen) + " exceeds the file size (" +
                                std::to_string(n) + " bytes)");
  const char* h = reinterpret_cast<const char*>(d + prefix);
  PyValue top = LiteralParser(h, h + hlen, name).parse_top();
  if (top.kind != PyValue::Dict) throw FormatError(name, "bad npy header: not a dictionary");

  const PyValue* descr = nullptr;
  const PyValue* fortran = nullptr;
  const PyValue* shape = nullptr;
  for (const auto& kv : top.dict) {
    if (kv.first == "descr") descr = &kv.second;
    else if (kv.first == "fortran_order") fortran = &kv.second;
    else if (kv.first == "shape") shape = &kv.second;
    else throw FormatError(name, "bad npy header: unexpected key '" + kv.first + "'");
  }
  if (!descr || !fortran || !shape)
    throw FormatError(name, "bad npy header: needs keys 'descr', 'fortran_order' and 'shape'");

  NpyHeader hd;
  if (descr->kind != PyValue::Str)
    throw FormatError(name, "unsupported npy dtype " + descr->text + " (structured dtypes are not supported)");
  if (!parse_descr(descr->str, &hd.dtype, &hd.swap))
    throw FormatError(name, "unsupported npy dtype '" + descr->str +
                                "' (supported: bool, int8-64, uint8-64, float16/32/64)");
  if (fortran->kind != PyValue::Bool)
    throw FormatError(name, "bad npy header: 'fortran_order' is not True/False: " + fortran->text);
  hd.fortran = fortran->boolean;
  if (shape->kind != PyValue::Tuple) throw FormatError(name, "bad npy header: 'shape' is not a tuple: " + shape->text);
  if (shape->items.size() > 64) throw FormatError(name, "bad npy header: too many dimensions");

  // The product of the non-zero dimensions must fit in int64 even for empty
  // arrays, so that strides and element counts computed later cannot overflow.
  int64_t nonzero_product = 1;
  bool overflow = false, empty = false;
  for (const auto& it : shape->items) {
    if (it.kind != PyValue::Int || it.integer < 0)
      throw FormatError(name, "bad npy header: invalid dimension " + it.text + " in shape " + shape->text);
    hd.shape.push_back(it.integer);
    if (it.integer == 0) empty = true;
    else if (__builtin_mul_overflow(nonzero_product, it.integer, &nonzero_product)) overflow = true;
  }
  const uint64_t numel = empty ? 0 : static_cast<uint64_t>(nonzero_product);
  const uint64_t es = dtype_size(hd.dtype);
  if (overflow || __builtin_mul_overflow(numel, es, &hd.data_bytes))
    throw FormatError(name, "npy shape " + shape->text + " is too large");

  hd.data_offset = prefix + hlen;
  const uint64_t avail = n - hd.data_offset;
  if (hd.data_bytes > avail)
    throw FormatError(name, "truncated npy data: shape " + shape->text + " of " + dtype_name(hd.dtype) + " needs " +
                                std::to_string(hd.data_bytes) + " bytes but the file has " + std::to_string(avail) +
                                " after the header");
  return hd;
}

void byte_swap(uint8_t* p, size_t count, size_t es) {
  for (size_t i = 0; i < count; ++i, p += es) std::reverse(p, p + es);
}

// Whether the stored order equals C order (Fortran order of <= 1 non-unit dim).
bool is_c_layout(const NpyHeader& hd) {
  if (!hd.fortran) return true;
  int big = 0;
  for (int64_t d : hd.shape) big += d > 1;
  return big <= 1;
}

Array decode_copy(const NpyHeader& hd, const uint8_t* file) {
  Array a = Array::zeros(hd.dtype, hd.shape);
  uint8_t* out = a.mutable_bytes();
  const size_t es = dtype_size(hd.dtype);
  const size_t count = static_cast<size_t>(hd.data_bytes / es);
  if (hd.data_bytes) std::memcpy(out, file + hd.data_offset, static_cast<size_t>(hd.data_bytes));
  if (hd.swap) byte_swap(out, count, es);
  if (hd.dtype == DType::Bool)
    for (size_t i = 0; i < count; ++i) out[i] = out[i] != 0;
  if (is_c_layout(hd)) return a;
  // Reinterpret the buffer with column-major strides, then copy to C order.
  std::vector<int64_t> st(hd.shape.size());
  int64_t acc = 1;
  for (size_t i = 0; i < hd.shape.size(); ++i) {
    st[i] = acc;
    acc *= hd.shape[i];
  }
  a.strides = std::move(st);
  return a.contiguous();
}

std::string descr_of(DType t) {
  const char order = dtype_size(t) == 1 ? '|' : (kHostLittle ? '<' : '>');
  switch (t) {
    case DType::Bool: return "|b1";
    case DType::U8: return "|u1";
    case DType::I8: return "|i1";
    case DType::U16: return std::string(1, order) + "u2";
    case DType::I16: return std::string(1, order) + "i2";
    case DType::U32: return std::string(1, order) + "u4";
    case DType::I32: return std::string(1, order) + "i4";
    case DType::U64: return std::string(1, order) + "u8";
    case DType::I64: return std::string(1, order) + "i8";
    case DType::F16: return std::string(1, order) + "f2";
    case DType::F32: return std::string(1, order) + "f4";
    case DType::F64: return std::string(1, order) + "f8";
    case DType::BF16: break;
  }
  throw Error(std::string("npy has no dtype for ") + dtype_name(t) + "; convert the array first (e.g. to float32)");
}

// Magic, version, length and the padded header dictionary (a multiple of 64 bytes).
std::string header_bytes(const Array& a) {
  std::string dict = "{'descr': '" + descr_of(a.dtype) + "', 'fortran_order': False, 'shape': (";
  for (size_t i = 0; i < a.shape.size(); ++i) dict += (i ? ", " : "") + std::to_string(a.shape[i]);
  if (a.shape.size() == 1) dict += ',';
  dict += "), }";
  for (int version = 1; version <= 2; ++version) {
    const size_t prefix = version == 1 ? 10 : 12;
    size_t total = prefix + dict.size() + 1;  // + '\n'
    total = (total + 63) / 64 * 64;
    const size_t hlen = total - prefix;
    if (version == 1 && hlen > 65535) continue;
    std::string out(kMagic, kMagicLen);
    out += static_cast<char>(version);
    out += '\0';
    for (size_t i = 0; i < prefix - 8; ++i) out += static_cast<char>((hlen >> (8 * i)) & 0xff);
    out += dict;
    out.append(hlen - dict.size() - 1, ' ');
    out += '\n';
    return out;
  }
  throw Error("npy header too large");
}

// The C-ordered, little-endian payload of `a` (a copy only where needed).
Array payload(const Array& a) {
  Array c = a.contiguous();
  const size_t es = dtype_size(c.dtype);
  bool normalise_bool = false;
  if (c.dtype == DType::Bool) {
    const uint8_t* b = c.bytes();
    for (int64_t i = 0; i < c.numel() && !normalise_bool; ++i) normalise_bool = b[i] > 1;
  }
  if (!normalise_bool && (kHostLittle || es == 1)) return c;
  Array out = Array::zeros(c.dtype, c.shape);
  if (c.nbytes()) std::memcpy(out.mutable_bytes(), c.bytes(), c.nbytes());
  uint8_t* p = out.mutable_bytes();
  if (normalise_bool)
    for (size_t i = 0; i < out.nbytes(); ++i) p[i] = p[i] != 0;
  if (!kHostLittle && es > 1) byte_swap(p, out.nbytes() / es, es);
  return out;
}

}  // namespace

Array read_npy_bytes(const uint8_t* data, size_t size, const std::string& name) {
  return guard_reading(name, [&] {
    const NpyHeader hd = parse_header(data, size, name);
    return decode_copy(hd, data);
  });
}

Array read_npy(const std::string& path) {
  // Mapping instead of reading avoids holding the file twice while decoding.
  const MappedFile m = map_file(path);
  return read_npy_bytes(m.data.get(), static_cast<size_t>(m.size), path);
}

static Array map_npy_unguarded(const std::string& path);

Array map_npy(const std::string& path) {
  return guard_reading(path, [&] { return map_npy_unguarded(path); });
}

static Array map_npy_unguarded(const std::string& path) {
  const MappedFile m = map_file(path);
  const NpyHeader hd = parse_header(m.data.get(), static_cast<size_t>(m.size), path);
  const size_t es = dtype_size(hd.dtype);
  bool zero_copy = !hd.swap && is_c_layout(hd) && hd.data_offset % es == 0;
  if (zero_copy && hd.dtype == DType::Bool) {  // bool bytes must be 0/1 to be used in place
    const uint8_t* b = m.data.get() + hd.data_offset;
    for (uint64_t i = 0; i < hd.data_bytes && zero_copy; ++i) zero_copy = b[i] <= 1;
  }
  if (!zero_copy) return decode_copy(hd, m.data.get());
  Array a;
  a.dtype = hd.dtype;
  a.shape = hd.shape;
  a.strides = contiguous_strides(a.shape);
  a.offset = 0;
  // Aliasing constructor: points at the payload, keeps the whole mapping alive.
  a.data = std::shared_ptr<const uint8_t>(m.data, m.data.get() + hd.data_offset);
  a.storage_bytes = static_cast<size_t>(hd.data_bytes);
  return a;
}

std::vector<uint8_t> npy_bytes(const Array& a) {
  const std::string h = header_bytes(a);
  const Array p = payload(a);
  std::vector<uint8_t> out(h.begin(), h.end());
  out.insert(out.end(), p.bytes(), p.bytes() + p.nbytes());
  return out;
}

void write_npy(const std::string& path, const Array& a) {
  const std::string h = header_bytes(a);
  const Array p = payload(a);
  write_file_atomic(path, [&](std::FILE* f) {
    if (std::fwrite(h.data(), 1, h.size(), f) != h.size()) throw FormatError(path, "write failed");
    const size_t n = p.nbytes();
    if (n && std::fwrite(p.bytes(), 1, n, f) != n) throw FormatError(path, "write failed");
  });
}

}  // namespace codetalker::io
