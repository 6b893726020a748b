// The pickle reader (pickle.h): a VM over protocols 0-5 that builds inert Values, numpy
// arrays reconstructed from their payloads, no code run; the loaders of array dicts.
#include "codetalker/io/pickle.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <unordered_map>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/reading.h"
#include "pickle_text.h"

namespace codetalker::io::pickle {

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// ---------------------------------------------------------------- numpy

struct NpType {
  DType dtype;
  bool ok;
};

static NpType numpy_type(const std::string& code) {
  static const std::unordered_map<std::string, DType> m = {
      {"b1", DType::Bool}, {"?", DType::Bool},  {"u1", DType::U8},   {"i1", DType::I8},
      {"u2", DType::U16},  {"i2", DType::I16},  {"u4", DType::U32},  {"i4", DType::I32},
      {"u8", DType::U64},  {"i8", DType::I64},  {"f2", DType::F16},  {"f4", DType::F32},
      {"f8", DType::F64},  {"B", DType::U8},    {"b", DType::I8},    {"e", DType::F16},
      {"f", DType::F32},   {"d", DType::F64},   {"h", DType::I16},   {"H", DType::U16},
      {"l", DType::I64},   {"q", DType::I64},   {"Q", DType::U64},   {"L", DType::U64},
      {"i", DType::I32},   {"I", DType::U32}};
  auto it = m.find(code);
  if (it == m.end()) return {DType::F32, false};
  return {it->second, true};
}

static void byteswap(uint8_t* p, size_t n, size_t width) {
  if (width <= 1) return;
  for (size_t off = 0; off + width <= n; off += width) std::reverse(p + off, p + off + width);
}

// ---------------------------------------------------------------- VM

namespace {

// Globals the VM understands (Python-2 names are mapped first).
const std::set<std::string>& builtin_globals() {
  static const std::set<std::string> s = {
      "collections.OrderedDict",
      "numpy.core.multiarray._reconstruct", "numpy._core.multiarray._reconstruct",
      "numpy.core.multiarray.scalar", "numpy._core.multiarray.scalar",
      "numpy.core.numeric._frombuffer", "numpy._core.numeric._frombuffer",
      "numpy.ndarray", "numpy.dtype",
      "_codecs.encode",
      "builtins.set", "builtins.frozenset", "builtins.bytearray", "builtins.bytes",
      "builtins.object", "builtins.dict", "builtins.list", "builtins.tuple",
      "copyreg._reconstructor",
  };
  return s;
}

class VM {
 public:
  VM(const uint8_t* d, size_t n, const std::string& name, const LoadOptions& o)
      : d_(d), n_(n), name_(name), o_(o),
        budget_(o.max_bytes ? o.max_bytes : (uint64_t(64) << 20) + 32 * uint64_t(n)) {}

  ~VM() {
    // Break any reference cycles a hostile pickle made (a list holding itself)
    // so nothing leaks; every value made is listed in all_. Values of the
    // (checked, acyclic) result tree are kept.
    for (auto& v : all_) {
      if (reachable_.count(v.get())) continue;
      v->items.clear();
      v->entries.clear();
      v->state.reset();
    }
  }

  ValuePtr run();

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw FormatError(name_, "pickle: " + what + " (at byte " + std::to_string(op_pos_) + ")");
  }

  // Every value the VM makes passes here: its own size and payload are charged.
  ValuePtr track(ValuePtr v) {
    charge(sizeof(Value) + v->text.size() + v->items.size() * sizeof(ValuePtr) +
           v->entries.size() * sizeof(v->entries[0]) + v->array.storage_bytes);
    all_.push_back(v);
    return v;
  }
  // A value made by a caller's callback (persistent_load, on_call): its payload (e.g. a
  // checkpoint storage, a view of one) is the caller's memory, not the VM's; only the node counts.
  ValuePtr adopt(ValuePtr v) {
    charge(sizeof(Value));
    all_.push_back(v);
    return v;
  }
  void charge(uint64_t bytes) {
    charged_ += bytes;
    if (charged_ > budget_)
      fail("allocation budget exceeded: the pickle builds more than " + std::to_string(budget_ >> 20) +
           " MiB from " + std::to_string(n_) + " input bytes");
  }
  ValuePtr mk(Kind k) { return track(Value::of_kind(k)); }

  void need(size_t k) const {
    if (k > n_ - p_) fail("truncated input: needs " + std::to_string(k) + " more bytes, " +
                          std::to_string(n_ - p_) + " left");
  }
  uint8_t u8() { need(1); return d_[p_++]; }
  uint64_t le(size_t width) {
    need(width);
    uint64_t v = 0;
    for (size_t i = 0; i < width; ++i) v |= static_cast<uint64_t>(d_[p_ + i]) << (8 * i);
    p_ += width;
    return v;
  }
  std::string take(uint64_t len) {
    if (len > n_ - p_) fail("length " + std::to_string(len) + " exceeds the " +
                            std::to_string(n_ - p_) + " bytes left");
    charge(len);
    std::string s(reinterpret_cast<const char*>(d_ + p_), static_cast<size_t>(len));
    p_ += static_cast<size_t>(len);
    return s;
  }
  std::string line() {
    const void* nl = std::memchr(d_ + p_, '\n', n_ - p_);
    if (!nl) fail("truncated input: missing newline");
    size_t len = static_cast<const uint8_t*>(nl) - (d_ + p_);
    std::string s(reinterpret_cast<const char*>(d_ + p_), len);
    p_ += len + 1;
    if (!s.empty() && s.back() == '\r') s.pop_back();
    return s;
  }

  void push(ValuePtr v) {
    if (stack_.size() >= o_.max_stack) fail("stack limit exceeded");
    stack_.push_back(std::move(v));
  }
  ValuePtr pop() {
    if (stack_.size() <= floor()) fail("stack underflow");
    ValuePtr v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  ValuePtr& top() {
    if (stack_.size() <= floor()) fail("stack underflow");
    return stack_.back();
  }
  size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  std::vector<ValuePtr> pop_mark() {
    if (marks_.empty()) fail("no MARK on the stack");
    size_t m = marks_.back();
    marks_.pop_back();
    std::vector<ValuePtr> out(std::make_move_iterator(stack_.begin() + static_cast<std::ptrdiff_t>(m)),
                              std::make_move_iterator(stack_.end()));
    stack_.resize(m);
    return out;
  }

  void memo_put(uint64_t idx, const ValuePtr& v) {
    if (memo_.size() >= o_.max_memo && !memo_.count(idx)) fail("memo limit exceeded");
    memo_[idx] = v;
  }
  void memo_get_push(uint64_t idx) { push(memo_get(idx)); }
  ValuePtr memo_get(uint64_t idx) {
    auto it = memo_.find(idx);
    if (it == memo_.end()) fail("memo index " + std::to_string(idx) + " was never stored");
    return it->second;
  }

  int64_t parse_int_text(const std::string& s, bool allow_l) {
    std::string t = s;
    if (allow_l && !t.empty() && (t.back() == 'L' || t.back() == 'l')) t.pop_back();
    if (t.empty()) fail("empty integer literal");
    size_t i = 0;
    bool neg = false;
    if (t[0] == '-' || t[0] == '+') { neg = t[0] == '-'; i = 1; }
    if (i >= t.size()) fail("bad integer literal '" + s.substr(0, 40) + "'");
    uint64_t v = 0;
    const uint64_t limit = neg ? uint64_t(1) << 63 : (uint64_t(1) << 63) - 1;
    for (; i < t.size(); ++i) {
      if (t[i] < '0' || t[i] > '9') fail("bad integer literal '" + s.substr(0, 40) + "'");
      uint64_t dgt = static_cast<uint64_t>(t[i] - '0');
      if (v > (limit - dgt) / 10) fail("integer literal too large for int64");
      v = v * 10 + dgt;
    }
    return neg ? static_cast<int64_t>(0 - v) : static_cast<int64_t>(v);
  }

  int64_t decode_long(const std::string& b) {
    if (b.empty()) return 0;
    size_t n = b.size();
    // Drop redundant sign-extension bytes.
    auto at = [&](size_t i) { return static_cast<uint8_t>(b[i]); };
    bool neg = at(n - 1) & 0x80;
    while (n > 8 && at(n - 1) == (neg ? 0xFF : 0x00) && ((at(n - 2) & 0x80) != 0) == neg) --n;
    if (n > 8) fail("integer too large for int64 (" + std::to_string(b.size()) + " bytes)");
    uint64_t v = 0;
    for (size_t i = 0; i < n; ++i) v |= static_cast<uint64_t>(at(i)) << (8 * i);
    if (neg && n < 8) v |= ~uint64_t(0) << (8 * n);
    return static_cast<int64_t>(v);
  }

  std::string decode_raw_unicode_escape(const std::string& s) {
    std::string out;
    for (size_t i = 0; i < s.size(); ++i) {
      unsigned char c = static_cast<unsigned char>(s[i]);
      if (c == '\\' && i + 1 < s.size() && (s[i + 1] == 'u' || s[i + 1] == 'U')) {
        size_t w = s[i + 1] == 'u' ? 4 : 8;
        if (i + 2 + w > s.size()) fail("truncated \\u escape in UNICODE");
        uint32_t cp = 0;
        for (size_t k = 0; k < w; ++k) {
          int h = hexval(s[i + 2 + k]);
          if (h < 0) fail("bad \\u escape in UNICODE");
          cp = cp * 16 + static_cast<uint32_t>(h);
        }
        if (cp > 0x10FFFF) fail("code point out of range in UNICODE");
        put_utf8(out, cp);
        i += 1 + w;
      } else {
        put_utf8(out, c);
      }
    }
    return out;
  }

  // Protocol-0 STRING: a quoted Python literal with backslash escapes -> bytes.
  std::string decode_string_literal(const std::string& s) {
    if (s.size() < 2 || (s[0] != '\'' && s[0] != '"') || s.back() != s[0])
      fail("STRING argument is not a quoted string");
    std::string out;
    for (size_t i = 1; i + 1 < s.size(); ++i) {
      char c = s[i];
      if (c != '\\') { out += c; continue; }
      if (i + 2 >= s.size()) fail("trailing backslash in STRING");
      char e = s[++i];
      switch (e) {
        case 'n': out += '\n'; break;
        case 't': out += '\t'; break;
        case 'r': out += '\r'; break;
        case 'a': out += '\a'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'v': out += '\v'; break;
        case '\\': out += '\\'; break;
        case '\'': out += '\''; break;
        case '"': out += '"'; break;
        case '\n': break;
        case 'x': {
          if (i + 2 >= s.size() - 0) fail("truncated \\x escape in STRING");
          int h1 = hexval(s[i + 1]), h2 = hexval(s[i + 2]);
          if (h1 < 0 || h2 < 0) fail("bad \\x escape in STRING");
          out += static_cast<char>(h1 * 16 + h2);
          i += 2;
          break;
        }
        default:
          if (e >= '0' && e <= '7') {
            int v = e - '0';
            for (int k = 0; k < 2 && i + 1 + 1 < s.size() && s[i + 1] >= '0' && s[i + 1] <= '7'; ++k)
              v = v * 8 + (s[++i] - '0');
            out += static_cast<char>(v & 0xFF);
          } else {
            out += '\\';
            out += e;
          }
      }
    }
    return out;
  }

  ValuePtr resolve_global(std::string module, std::string name) {
    if (module == "__builtin__") module = "builtins";
    if (module == "copy_reg") module = "copyreg";
    std::string q = module + "." + name;
    if (!builtin_globals().count(q) && !o_.allowed_globals.count(q))
      fail("refers to global '" + q + "', which is not allowed");
    return track(Value::global(q));
  }

  // Raw bytes of a Bytes value or a latin1-encodable Str (Python-2 pickles).
  std::string raw_bytes(const ValuePtr& v, const char* what) {
    if (v && v->kind == Kind::Bytes) return v->text;
    std::string out;
    if (v && v->kind == Kind::Str && utf8_to_latin1(v->text, out)) return out;
    fail(std::string(what) + ": expected bytes, got " + (v ? v->describe() : "null"));
  }

  ValuePtr make_array(const ValuePtr& dt, const std::vector<int64_t>& shape, bool fortran,
                      const std::string& raw) {
    if (!dt || dt->kind != Kind::Dtype) fail("ndarray: expected a numpy dtype");
    NpType t = numpy_type(dt->text);
    if (!t.ok) fail("ndarray: unsupported numpy dtype '" + dt->text.substr(0, 20) + "'");
    uint64_t numel = 1;
    for (int64_t s : shape) {
      if (s < 0) fail("ndarray: negative dimension");
      if (s != 0 && numel > (uint64_t(1) << 62) / static_cast<uint64_t>(s)) fail("ndarray: shape too large");
      numel *= static_cast<uint64_t>(s);
    }
    size_t item = dtype_size(t.dtype);
    if (numel > raw.size() / item || numel * item != raw.size())
      fail("ndarray: " + std::to_string(raw.size()) + " data bytes for " + std::to_string(numel) +
           " elements of " + dtype_name(t.dtype));
    std::vector<int64_t> sh = shape;
    if (fortran) std::reverse(sh.begin(), sh.end());
    Array a = Array::zeros(t.dtype, sh);
    if (!raw.empty()) std::memcpy(a.mutable_bytes(), raw.data(), raw.size());
    if (dt->i == '>') byteswap(a.mutable_bytes(), raw.size(), item);
    if (fortran && shape.size() > 1) {
      // Data is the C-order array of reversed shape: transpose it back.
      Array v = a;
      v.shape = shape;
      v.strides = contiguous_strides(sh);
      std::reverse(v.strides.begin(), v.strides.end());
      a = v.contiguous();
    }
    return track(Value::ndarray(std::move(a)));
  }

  std::vector<int64_t> int_tuple(const ValuePtr& v, const char* what) {
    if (!v || (v->kind != Kind::Tuple && v->kind != Kind::List)) fail(std::string(what) + ": expected a tuple");
    std::vector<int64_t> out;
    for (const auto& it : v->items) {
      if (!it || it->kind != Kind::Int) fail(std::string(what) + ": expected ints");
      out.push_back(it->i);
    }
    if (out.size() > 64) fail(std::string(what) + ": too many dimensions");
    return out;
  }

  ValuePtr call(const ValuePtr& fn, const ValuePtr& argv) {
    if (!fn || fn->kind != Kind::Global) fail("call of a non-global (" + (fn ? fn->describe() : "null") + ")");
    if (!argv || argv->kind != Kind::Tuple) fail("call arguments are not a tuple");
    const std::string& q = fn->text;
    const auto& a = argv->items;
    if (q == "collections.OrderedDict" || q == "builtins.dict") {
      auto d = mk(Kind::Dict);
      d->ordered = q == "collections.OrderedDict";
      if (!a.empty()) {
        if (a[0]->kind == Kind::Dict) {
          for (auto& e : a[0]->entries) d->set(e.first, e.second);
        } else if (a[0]->kind == Kind::List || a[0]->kind == Kind::Tuple) {
          for (auto& e : a[0]->items) {
            if ((e->kind != Kind::Tuple && e->kind != Kind::List) || e->items.size() != 2)
              fail(q + ": items are not pairs");
            dict_set(d, e->items[0], e->items[1]);
          }
        } else {
          fail(q + ": unsupported argument " + a[0]->describe());
        }
      }
      return d;
    }
    if (q == "builtins.set" || q == "builtins.frozenset" || q == "builtins.list" || q == "builtins.tuple") {
      auto s = mk(q == "builtins.list" ? Kind::List : q == "builtins.tuple" ? Kind::Tuple : Kind::Set);
      if (!a.empty()) {
        if (a[0]->kind != Kind::List && a[0]->kind != Kind::Tuple && a[0]->kind != Kind::Set)
          fail(q + ": unsupported argument " + a[0]->describe());
        charge(a[0]->items.size() * sizeof(ValuePtr));
        s->items = a[0]->items;
      }
      return s;
    }
    if (q == "builtins.bytearray" || q == "builtins.bytes" || q == "_codecs.encode") {
      if (a.empty()) return track(Value::bytes(""));
      if (a[0]->kind == Kind::Bytes) return track(Value::bytes(a[0]->text));
      if (a[0]->kind == Kind::List) {
        std::string out;
        for (auto& e : a[0]->items) {
          if (e->kind != Kind::Int || e->i < 0 || e->i > 255) fail(q + ": bad byte value");
          out += static_cast<char>(e->i);
        }
        return track(Value::bytes(out));
      }
      if (a[0]->kind != Kind::Str) fail(q + ": unsupported argument " + a[0]->describe());
      std::string enc = a.size() > 1 && a[1]->kind == Kind::Str ? a[1]->text : "utf-8";
      std::transform(enc.begin(), enc.end(), enc.begin(), [](char c) { return static_cast<char>(std::tolower(c)); });
      if (enc == "latin1" || enc == "latin-1" || enc == "iso-8859-1" || enc == "iso8859-1") {
        std::string out;
        if (!utf8_to_latin1(a[0]->text, out)) fail(q + ": text is not latin1-encodable");
        return track(Value::bytes(out));
      }
      if (enc == "utf-8" || enc == "utf8") return track(Value::bytes(a[0]->text));
      fail(q + ": unsupported encoding '" + enc.substr(0, 20) + "'");
    }
    if (q == "numpy.dtype") {
      if (a.empty() || a[0]->kind != Kind::Str) fail("numpy.dtype: expected a type code");
      auto v = mk(Kind::Dtype);
      v->text = a[0]->text;
      v->i = '<';
      return v;
    }
    if (q == "numpy.core.multiarray._reconstruct" || q == "numpy._core.multiarray._reconstruct") {
      if (a.empty() || a[0]->kind != Kind::Global || a[0]->text != "numpy.ndarray")
        fail(q + ": only numpy.ndarray can be reconstructed");
      // An empty placeholder; BUILD fills it in.
      auto v = mk(Kind::Object);
      v->text = "numpy.ndarray";
      return v;
    }
    if (q == "numpy.core.multiarray.scalar" || q == "numpy._core.multiarray.scalar") {
      if (a.size() != 2) fail(q + ": expected (dtype, bytes)");
      return make_array(a[0], {}, false, raw_bytes(a[1], q.c_str()));
    }
    if (q == "numpy.core.numeric._frombuffer" || q == "numpy._core.numeric._frombuffer") {
      if (a.size() != 4) fail(q + ": expected (buffer, dtype, shape, order)");
      bool fortran = a[3]->kind == Kind::Str && a[3]->text == "F";
      return make_array(a[1], int_tuple(a[2], q.c_str()), fortran, raw_bytes(a[0], q.c_str()));
    }
    if (q == "copyreg._reconstructor") {
      if (a.size() < 2 || a[0]->kind != Kind::Global) fail(q + ": expected (class, base, state)");
      const std::string& cls = a[0]->text;
      if (builtin_globals().count(cls) && cls != "builtins.object") {
        if (cls == "collections.OrderedDict" || cls == "builtins.dict") return mk(Kind::Dict);
        if (cls == "builtins.list") return mk(Kind::List);
      }
      auto obj = track(Value::object(cls, {}));
      if (a.size() > 2 && a[2]->kind != Kind::None) obj->items.push_back(a[2]);
      return obj;
    }
    if (q == "numpy.ndarray" || q == "builtins.object") fail("call of " + q + " is not supported");
    if (o_.on_call) {
      ValuePtr r = o_.on_call(q, a);
      if (r) return adopt(r);
    }
    return track(Value::object(q, a));
  }

  void dict_set(const ValuePtr& d, const ValuePtr& k, const ValuePtr& v) {
    try {
      d->set(k, v);
    } catch (const FormatError&) {
      throw;
    } catch (const Error& e) {
      fail(e.what());
    }
  }

  void setitems(const ValuePtr& target, std::vector<ValuePtr>& kv) {
    if (kv.size() % 2) fail("SETITEMS with an odd number of items");
    if (target->kind == Kind::Dict) {
      for (size_t i = 0; i < kv.size(); i += 2) dict_set(target, kv[i], kv[i + 1]);
    } else if (target->kind == Kind::Object) {
      for (size_t i = 0; i < kv.size(); i += 2) target->entries.emplace_back(kv[i], kv[i + 1]);
    } else {
      fail("SETITEM on a " + target->describe());
    }
    charge(kv.size() / 2 * sizeof(target->entries[0]));
  }

  void appends(const ValuePtr& target, std::vector<ValuePtr>& xs) {
    if (target->kind != Kind::List && target->kind != Kind::Object) fail("APPEND on a " + target->describe());
    if (target->items.size() + xs.size() > o_.max_stack * 8) fail("list too long");
    charge(xs.size() * sizeof(ValuePtr));
    for (auto& x : xs) target->items.push_back(x);
  }

  void build(ValuePtr& target, const ValuePtr& st) {
    if (target->kind == Kind::Object && target->text == "numpy.ndarray" && !target->state) {
      // numpy ndarray.__setstate__: (version, shape, dtype, is_fortran, rawdata) or without version.
      if (st->kind != Kind::Tuple || (st->items.size() != 5 && st->items.size() != 4))
        fail("ndarray state is not a 4/5-tuple");
      size_t o = st->items.size() == 5 ? 1 : 0;
      const auto& s = st->items;
      bool fortran = s[o + 2]->kind == Kind::Bool ? s[o + 2]->b : (s[o + 2]->kind == Kind::Int && s[o + 2]->i);
      if (s[o + 3]->kind == Kind::List) fail("ndarray of Python objects is not supported");
      ValuePtr arr = make_array(s[o + 1], int_tuple(s[o], "ndarray shape"), fortran,
                                raw_bytes(s[o + 3], "ndarray data"));
      // Replace the placeholder in place so memo references see the array.
      target->kind = Kind::Array;
      target->array = arr->array;
      target->text.clear();
      return;
    }
    if (target->kind == Kind::Dtype) {
      if (st->kind != Kind::Tuple || st->items.size() < 2 || st->items[1]->kind != Kind::Str ||
          st->items[1]->text.size() != 1)
        fail("dtype state is not (version, byteorder, ...)");
      char e = st->items[1]->text[0];
      if (e != '<' && e != '>' && e != '|' && e != '=') fail("dtype: bad byte order");
      if (e == '=' || e == '|') e = '<';
      target->i = e;
      return;
    }
    if (target->kind == Kind::Dict) {
      // Instance attributes (e.g. a state_dict's _metadata), not items.
      if (st->kind == Kind::Dict || st->kind == Kind::Tuple) {
        target->state = st;
        return;
      }
      if (st->kind == Kind::None) return;
      fail("BUILD of a dict with " + st->describe());
    }
    if (target->kind == Kind::Object) {
      target->state = st;
      return;
    }
    fail("BUILD on a " + target->describe());
  }

  void check_tree(const ValuePtr& root);

  const uint8_t* d_;
  size_t n_;
  size_t p_ = 0;
  size_t op_pos_ = 0;
  const std::string& name_;
  const LoadOptions& o_;
  std::vector<ValuePtr> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, ValuePtr> memo_;
  std::vector<ValuePtr> all_;
  uint64_t budget_ = 0, charged_ = 0;
  std::unordered_map<const Value*, int> reachable_;
};

// Rejects cycles and trees deeper than max_depth (iteratively: no recursion).
void VM::check_tree(const ValuePtr& root) {
  std::unordered_map<const Value*, int> depth;
  struct Publish {  // hand the reachable set over only when the check passes
    std::unordered_map<const Value*, int>& from;
    std::unordered_map<const Value*, int>& to;
    bool ok = false;
    ~Publish() { if (ok) to.swap(from); }
  } publish{depth, reachable_};  // finished nodes: height; -1: on the path
  struct Frame {
    const Value* v;
    size_t next;
    int h;
  };
  std::vector<Frame> st;
  auto children = [](const Value* v, size_t i) -> const Value* {
    size_t ni = v->items.size();
    if (i < ni) return v->items[i].get();
    i -= ni;
    if (i < 2 * v->entries.size()) return (i % 2 ? v->entries[i / 2].second : v->entries[i / 2].first).get();
    i -= 2 * v->entries.size();
    if (i == 0) return v->state.get();
    return reinterpret_cast<const Value*>(1);  // end marker
  };
  const Value* end = reinterpret_cast<const Value*>(1);
  st.push_back({root.get(), 0, 0});
  depth[root.get()] = -1;
  while (!st.empty()) {
    Frame& fr = st.back();
    const Value* c = children(fr.v, fr.next++);
    if (c == end) {
      depth[fr.v] = fr.h;
      int h = fr.h;
      st.pop_back();
      if (!st.empty()) st.back().h = std::max(st.back().h, h + 1);
      continue;
    }
    if (!c) continue;
    auto it = depth.find(c);
    if (it != depth.end()) {
      if (it->second < 0) fail("recursive structure (a container holds itself)");
      fr.h = std::max(fr.h, it->second + 1);
      if (fr.h > o_.max_depth) fail("nesting deeper than " + std::to_string(o_.max_depth));
      continue;
    }
    if (static_cast<int>(st.size()) >= o_.max_depth) fail("nesting deeper than " + std::to_string(o_.max_depth));
    depth[c] = -1;
    st.push_back({c, 0, 0});
  }
  publish.ok = true;
}

ValuePtr VM::run() {
  while (true) {
    op_pos_ = p_;
    if (p_ >= n_) fail("truncated input: no STOP opcode");
    uint8_t op = d_[p_++];
    switch (op) {
      case 0x80: {  // PROTO
        uint8_t v = u8();
        if (v > 5) fail("unsupported pickle protocol " + std::to_string(v));
        break;
      }
      case 0x95: {  // FRAME
        uint64_t len = le(8);
        if (len > n_ - p_) fail("frame of " + std::to_string(len) + " bytes exceeds the input");
        break;
      }
      case '.': {  // STOP
        ValuePtr v = pop();
        check_tree(v);
        return v;
      }
      case '(': marks_.push_back(stack_.size()); if (marks_.size() > o_.max_stack) fail("too many MARKs"); break;
      case '0': pop(); break;
      case '1': pop_mark(); break;
      case '2': push(top()); break;
      case 'N': push(mk(Kind::None)); break;
      case 0x88: push(track(Value::boolean(true))); break;
      case 0x89: push(track(Value::boolean(false))); break;
      case 'I': {
        std::string s = line();
        if (s == "00") push(track(Value::boolean(false)));
        else if (s == "01") push(track(Value::boolean(true)));
        else push(track(Value::integer(parse_int_text(s, false))));
        break;
      }
      case 'L': push(track(Value::integer(parse_int_text(line(), true)))); break;
      case 'J': push(track(Value::integer(static_cast<int32_t>(le(4))))); break;
      case 'K': push(track(Value::integer(static_cast<int64_t>(le(1))))); break;
      case 'M': push(track(Value::integer(static_cast<int64_t>(le(2))))); break;
      case 0x8a: push(track(Value::integer(decode_long(take(le(1)))))); break;
      case 0x8b: {
        int64_t n = static_cast<int32_t>(le(4));
        if (n < 0) fail("LONG4 with negative length");
        push(track(Value::integer(decode_long(take(static_cast<uint64_t>(n))))));
        break;
      }
      case 'F': {
        std::string s = line();
        char* endp = nullptr;
        double x = std::strtod(s.c_str(), &endp);
        if (s.empty() || endp != s.c_str() + s.size()) fail("bad float literal");
        push(track(Value::real(x)));
        break;
      }
      case 'G': {
        uint64_t bits = 0;
        need(8);
        for (int i = 0; i < 8; ++i) bits = (bits << 8) | d_[p_ + i];  // big-endian
        p_ += 8;
        double x;
        std::memcpy(&x, &bits, 8);
        push(track(Value::real(x)));
        break;
      }
      case 'S': push(track(Value::str(latin1_to_utf8(decode_string_literal(line()))))); break;
      case 'T': {
        int64_t n = static_cast<int32_t>(le(4));
        if (n < 0) fail("BINSTRING with negative length");
        push(track(Value::str(latin1_to_utf8(take(static_cast<uint64_t>(n))))));
        break;
      }
      case 'U': push(track(Value::str(latin1_to_utf8(take(le(1)))))); break;
      case 'V': push(track(Value::str(decode_raw_unicode_escape(line())))); break;
      case 'X': push(track(Value::str(take(le(4))))); break;
      case 0x8c: push(track(Value::str(take(le(1))))); break;
      case 0x8d: push(track(Value::str(take(le(8))))); break;
      case 'B': push(track(Value::bytes(take(le(4))))); break;
      case 'C': push(track(Value::bytes(take(le(1))))); break;
      case 0x8e: push(track(Value::bytes(take(le(8))))); break;
      case 0x96: push(track(Value::bytes(take(le(8))))); break;  // BYTEARRAY8
      case 0x97: fail("out-of-band buffers (NEXT_BUFFER) are not supported");
      case 0x98: top(); break;  // READONLY_BUFFER
      case ']': push(mk(Kind::List)); break;
      case ')': push(mk(Kind::Tuple)); break;
      case '}': push(mk(Kind::Dict)); break;
      case 0x8f: push(mk(Kind::Set)); break;
      case 'l': { auto v = mk(Kind::List); v->items = pop_mark(); push(v); break; }
      case 't': { auto v = mk(Kind::Tuple); v->items = pop_mark(); push(v); break; }
      case 0x91: { auto v = mk(Kind::Set); v->items = pop_mark(); push(v); break; }
      case 0x85: case 0x86: case 0x87: {
        size_t k = static_cast<size_t>(op - 0x84);
        if (stack_.size() < floor() + k) fail("stack underflow");
        auto v = mk(Kind::Tuple);
        v->items.assign(stack_.end() - static_cast<std::ptrdiff_t>(k), stack_.end());
        stack_.resize(stack_.size() - k);
        push(v);
        break;
      }
      case 'd': {
        auto items = pop_mark();
        auto v = mk(Kind::Dict);
        setitems(v, items);
        push(v);
        break;
      }
      case 'a': { std::vector<ValuePtr> x{pop()}; appends(top(), x); break; }
      case 'e': { auto x = pop_mark(); appends(top(), x); break; }
      case 0x90: {  // ADDITEMS
        auto x = pop_mark();
        ValuePtr& s = top();
        if (s->kind != Kind::Set) fail("ADDITEMS on a " + s->describe());
        charge(x.size() * sizeof(ValuePtr));
        for (auto& e : x) s->items.push_back(e);
        break;
      }
      case 's': {
        ValuePtr v = pop(), k = pop();
        std::vector<ValuePtr> kv{k, v};
        setitems(top(), kv);
        break;
      }
      case 'u': { auto kv = pop_mark(); setitems(top(), kv); break; }
      case 'g': memo_get_push(static_cast<uint64_t>(parse_int_text(line(), false))); break;
      case 'h': memo_get_push(le(1)); break;
      case 'j': memo_get_push(le(4)); break;
      case 'p': {
        int64_t idx = parse_int_text(line(), false);
        if (idx < 0) fail("negative memo index");
        memo_put(static_cast<uint64_t>(idx), top());
        break;
      }
      case 'q': { uint64_t i = le(1); memo_put(i, top()); break; }
      case 'r': { uint64_t i = le(4); memo_put(i, top()); break; }
      case 0x94: memo_put(memo_.size(), top()); break;
      case 'c': {
        std::string mod = line();
        std::string nm = line();
        push(resolve_global(mod, nm));
        break;
      }
      case 0x93: {  // STACK_GLOBAL
        ValuePtr nm = pop(), mod = pop();
        if (nm->kind != Kind::Str || mod->kind != Kind::Str) fail("STACK_GLOBAL needs two strings");
        push(resolve_global(mod->text, nm->text));
        break;
      }
      case 'R': {
        ValuePtr args = pop(), fn = pop();
        push(call(fn, args));
        break;
      }
      case 0x81: {  // NEWOBJ: cls.__new__(cls, *args)
        ValuePtr args = pop(), cls = pop();
        push(call(cls, args));
        break;
      }
      case 0x92: {  // NEWOBJ_EX
        ValuePtr kw = pop(), args = pop(), cls = pop();
        if (kw->kind != Kind::Dict || !kw->entries.empty()) fail("NEWOBJ_EX with keyword arguments");
        push(call(cls, args));
        break;
      }
      case 'i': {  // INST module\nname\n, MARK args
        std::string mod = line();
        std::string nm = line();
        ValuePtr g = resolve_global(mod, nm);
        auto args = track(Value::tuple(pop_mark()));
        push(call(g, args));
        break;
      }
      case 'o': {  // OBJ: MARK cls args...
        auto items = pop_mark();
        if (items.empty()) fail("OBJ without a class");
        ValuePtr cls = items[0];
        auto args = track(Value::tuple(std::vector<ValuePtr>(items.begin() + 1, items.end())));
        push(call(cls, args));
        break;
      }
      case 'b': {
        ValuePtr st = pop();
        build(top(), st);
        break;
      }
      case 'P': case 'Q': {
        ValuePtr pid = op == 'P' ? track(Value::str(line())) : pop();
        if (!o_.persistent_load) fail("persistent id without a persistent_load handler");
        ValuePtr v = o_.persistent_load(pid);
        if (!v) fail("persistent id was not resolved");
        push(adopt(v));
        break;
      }
      case 0x82: case 0x83: case 0x84: fail("extension registry opcodes (EXT1/2/4) are not supported");
      default: {
        char buf[8];
        std::snprintf(buf, sizeof buf, "0x%02x", op);
        fail(std::string("unknown opcode ") + buf);
      }
    }
  }
}

}  // namespace


// ---------------------------------------------------------------- entry points

ValuePtr loads(const uint8_t* data, size_t size, const std::string& name, const LoadOptions& opts) {
  if (!data && size) throw FormatError(name, "pickle: null input");
  static const uint8_t empty = 0;
  return guard_reading(name, [&] {
    VM vm(data ? data : &empty, size, name, opts);
    return vm.run();
  });
}

ValuePtr load(const std::string& path, const LoadOptions& opts) {
  std::vector<uint8_t> buf = read_file(path);
  return loads(buf.data(), buf.size(), path, opts);
}

std::map<std::string, io::Array> load_array_dict_bytes(const uint8_t* data, size_t size,
                                                       const std::string& name) {
  ValuePtr root = loads(data, size, name);
  if (root->kind != Kind::Dict) throw FormatError(name, "expected a pickled dict, got " + root->describe());
  std::map<std::string, io::Array> out;
  for (const auto& e : root->entries) {
    if (e.first->kind != Kind::Str) throw FormatError(name, "dict key is not a str: " + e.first->describe());
    if (e.second->kind != Kind::Array)
      throw FormatError(name, "value of '" + e.first->text + "' is not an array: " + e.second->describe());
    out[e.first->text] = e.second->array;
  }
  return out;
}

std::map<std::string, io::Array> load_array_dict(const std::string& path) {
  std::vector<uint8_t> buf = read_file(path);
  return load_array_dict_bytes(buf.data(), buf.size(), path);
}

}  // namespace codetalker::io::pickle
