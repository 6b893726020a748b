// The protocol-2 pickle writer (pickle.h): dumps, and templates.pkl-style dicts of arrays as
// numpy pickles them.
#include "codetalker/io/pickle.h"

#include <cstring>
#include <string>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "pickle_text.h"

namespace codetalker::io::pickle {

namespace {

class Writer {
 public:
  std::string out;

  void op(uint8_t c) { out += static_cast<char>(c); }
  void le(uint64_t v, int width) {
    for (int i = 0; i < width; ++i) out += static_cast<char>((v >> (8 * i)) & 0xFF);
  }
  void unicode(const std::string& s) {
    op('X');
    le(s.size(), 4);
    out += s;
  }
  void global(const std::string& qualname) {
    size_t dot = qualname.rfind('.');
    if (dot == std::string::npos) throw Error("pickle writer: global '" + qualname + "' has no module");
    // Memoize globals so repeated tensors stay small.
    auto it = memo_.find(qualname);
    if (it != memo_.end()) {
      get(it->second);
      return;
    }
    op('c');
    out += qualname.substr(0, dot) + "\n" + qualname.substr(dot + 1) + "\n";
    put(qualname);
  }
  void put(const std::string& key) {
    uint32_t idx = next_++;
    memo_[key] = idx;
    if (idx < 256) { op('q'); le(idx, 1); } else { op('r'); le(idx, 4); }
  }
  void get(uint32_t idx) {
    if (idx < 256) { op('h'); le(idx, 1); } else { op('j'); le(idx, 4); }
  }
  void integer(int64_t v) {
    if (v >= 0 && v < 256) { op('K'); le(static_cast<uint64_t>(v), 1); }
    else if (v >= 0 && v < 65536) { op('M'); le(static_cast<uint64_t>(v), 2); }
    else if (v >= INT32_MIN && v <= INT32_MAX) { op('J'); le(static_cast<uint64_t>(static_cast<uint32_t>(v)), 4); }
    else {
      op(0x8a);
      op(8);
      le(static_cast<uint64_t>(v), 8);
    }
  }
  void bytes(const std::string& raw) {
    // _codecs.encode('<latin1 text>', 'latin1'): how Python 3 writes bytes in protocol 2.
    global("_codecs.encode");
    unicode(latin1_to_utf8(raw));
    unicode("latin1");
    op(0x86);
    op('R');
  }
  void tuple_of(const std::vector<ValuePtr>& items, int depth) {
    if (items.empty()) { op(')'); return; }
    if (items.size() <= 3) {
      for (auto& it : items) value(*it, depth);
      op(static_cast<uint8_t>(0x84 + items.size()));
      return;
    }
    op('(');
    for (auto& it : items) value(*it, depth);
    op('t');
  }
  void array(const Array& a) {
    // numpy.core.multiarray._reconstruct(numpy.ndarray, (0,), b'b') + BUILD state
    if (a.dtype == DType::BF16) throw Error("pickle writer: numpy has no bfloat16");
    global("numpy.core.multiarray._reconstruct");
    global("numpy.ndarray");
    integer(0);
    op(0x85);
    bytes("b");
    op(0x87);
    op('R');
    op('(');
    integer(1);
    op('(');
    for (int64_t d : a.shape) integer(d);
    op('t');
    global("numpy.dtype");
    static const char* codes[] = {"b1", "u1", "i1", "u2", "i2", "u4", "i4", "u8", "i8", "f2", "bf", "f4", "f8"};
    unicode(codes[static_cast<int>(a.dtype)]);
    op(0x89);
    op(0x88);
    op(0x87);
    op('R');
    op('(');
    integer(3);
    unicode(dtype_size(a.dtype) == 1 ? "|" : "<");
    op('N'); op('N'); op('N');
    integer(-1); integer(-1); integer(0);
    op('t');
    op('b');
    op(0x89);  // is_fortran
    Array c = a.contiguous();
    bytes(std::string(reinterpret_cast<const char*>(c.bytes()), c.nbytes()));
    op('t');
    op('b');
  }
  void value(const Value& v, int depth) {
    if (depth > 1000) throw Error("pickle writer: nesting too deep");
    switch (v.kind) {
      case Kind::None: op('N'); break;
      case Kind::Bool: op(v.b ? 0x88 : 0x89); break;
      case Kind::Int: integer(v.i); break;
      case Kind::Float: {
        op('G');
        uint64_t bits;
        std::memcpy(&bits, &v.f, 8);
        for (int i = 7; i >= 0; --i) out += static_cast<char>((bits >> (8 * i)) & 0xFF);
        break;
      }
      case Kind::Str: unicode(v.text); break;
      case Kind::Bytes: bytes(v.text); break;
      case Kind::List:
        op(']');
        if (!v.items.empty()) {
          op('(');
          for (auto& it : v.items) value(*it, depth + 1);
          op('e');
        }
        break;
      case Kind::Tuple: tuple_of(v.items, depth + 1); break;
      case Kind::Set:
        global("builtins.set");
        op(']');
        if (!v.items.empty()) {
          op('(');
          for (auto& it : v.items) value(*it, depth + 1);
          op('e');
        }
        op(0x85);
        op('R');
        break;
      case Kind::Dict:
        if (v.ordered) {
          global("collections.OrderedDict");
          op(')');
          op('R');
        } else {
          op('}');
        }
        if (!v.entries.empty()) {
          op('(');
          for (auto& e : v.entries) {
            value(*e.first, depth + 1);
            value(*e.second, depth + 1);
          }
          op('u');
        }
        if (v.state) {
          value(*v.state, depth + 1);
          op('b');
        }
        break;
      case Kind::Array: array(v.array); break;
      case Kind::Global: global(v.text); break;
      case Kind::Object:
        global(v.text);
        tuple_of(v.items, depth + 1);
        op('R');
        if (v.state) {
          value(*v.state, depth + 1);
          op('b');
        }
        break;
      case Kind::Dtype:
        throw Error("pickle writer: bare numpy dtype values are not supported");
      case Kind::PersId:
        if (v.items.size() != 1 || !v.items[0]) throw Error("pickle writer: persid needs one id");
        value(*v.items[0], depth + 1);
        op('Q');
        break;
    }
  }

 private:
  std::unordered_map<std::string, uint32_t> memo_;
  uint32_t next_ = 0;
};

}  // namespace

std::string dumps(const Value& v) {
  Writer w;
  w.op(0x80);
  w.op(2);
  w.value(v, 0);
  w.op('.');
  return std::move(w.out);
}

void save_array_dict(const std::string& path, const std::map<std::string, io::Array>& arrays) {
  auto d = Value::dict();
  for (const auto& kv : arrays) d->set(kv.first, Value::ndarray(kv.second));
  std::string bytes = dumps(*d);
  write_file_atomic(path, bytes.data(), bytes.size());
}

}  // namespace codetalker::io::pickle
