// The inert values a pickle is read into (pickle.h): constructors, dict keys hashed like
// Python's (hashable kinds only), lookups and the short descriptions errors name.
#include "codetalker/io/pickle.h"

#include <cmath>
#include <cstring>
#include <sstream>

#include "codetalker/io/error.h"

namespace codetalker::io::pickle {

// ---------------------------------------------------------------- Value

ValuePtr Value::of_kind(Kind k) {
  auto v = std::make_shared<Value>();
  v->kind = k;
  return v;
}
ValuePtr Value::none() { return of_kind(Kind::None); }
ValuePtr Value::boolean(bool x) { auto v = of_kind(Kind::Bool); v->b = x; return v; }
ValuePtr Value::integer(int64_t x) { auto v = of_kind(Kind::Int); v->i = x; return v; }
ValuePtr Value::real(double x) { auto v = of_kind(Kind::Float); v->f = x; return v; }
ValuePtr Value::str(std::string x) { auto v = of_kind(Kind::Str); v->text = std::move(x); return v; }
ValuePtr Value::bytes(std::string x) { auto v = of_kind(Kind::Bytes); v->text = std::move(x); return v; }
ValuePtr Value::list(std::vector<ValuePtr> x) { auto v = of_kind(Kind::List); v->items = std::move(x); return v; }
ValuePtr Value::tuple(std::vector<ValuePtr> x) { auto v = of_kind(Kind::Tuple); v->items = std::move(x); return v; }
ValuePtr Value::dict(bool ordered) { auto v = of_kind(Kind::Dict); v->ordered = ordered; return v; }
ValuePtr Value::global(std::string q) { auto v = of_kind(Kind::Global); v->text = std::move(q); return v; }
ValuePtr Value::object(std::string q, std::vector<ValuePtr> args) {
  auto v = of_kind(Kind::Object);
  v->text = std::move(q);
  v->items = std::move(args);
  return v;
}
ValuePtr Value::ndarray(io::Array a) { auto v = of_kind(Kind::Array); v->array = std::move(a); return v; }
ValuePtr Value::persid(ValuePtr pid) { auto v = of_kind(Kind::PersId); v->items.push_back(std::move(pid)); return v; }

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::None: return "None";
    case Kind::Bool: return "bool";
    case Kind::Int: return "int";
    case Kind::Float: return "float";
    case Kind::Str: return "str";
    case Kind::Bytes: return "bytes";
    case Kind::List: return "list";
    case Kind::Tuple: return "tuple";
    case Kind::Dict: return "dict";
    case Kind::Set: return "set";
    case Kind::Array: return "ndarray";
    case Kind::Global: return "global";
    case Kind::Object: return "object";
    case Kind::Dtype: return "dtype";
    case Kind::PersId: return "persid";
  }
  return "?";
}

// Dict keys: hashable values are None/bool/int/float/str/bytes/global and
// tuples of those. Hashes are cached per Value (keys are immutable), so a
// long key reused through the memo costs its length once, not per use.
struct KeyOps {
  static uint64_t mix(uint64_t h, uint64_t x) {
    h ^= x + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
    return h;
  }
  static uint64_t bytes_hash(char tag, const std::string& s) {
    uint64_t h = 1469598103934665603ull ^ static_cast<uint8_t>(tag);
    for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
    return h;
  }
  // Python: True == 1 == 1.0 as dict keys.
  static bool as_integral(const Value& v, int64_t& out) {
    if (v.kind == Kind::Int) { out = v.i; return true; }
    if (v.kind == Kind::Bool) { out = v.b ? 1 : 0; return true; }
    if (v.kind == Kind::Float && std::isfinite(v.f) && v.f == std::floor(v.f) && std::fabs(v.f) < 9e18) {
      out = static_cast<int64_t>(v.f);
      return true;
    }
    return false;
  }
  static bool hash(const Value& v, uint64_t& out, int depth) {
    if (v.hashed_) { out = v.hash_; return true; }
    if (depth > 64) return false;
    uint64_t h;
    int64_t n;
    if (as_integral(v, n)) {
      h = mix(0x11, static_cast<uint64_t>(n));
    } else {
      switch (v.kind) {
        case Kind::None: h = 0x22; break;
        case Kind::Float: { uint64_t bits; std::memcpy(&bits, &v.f, 8); h = mix(0x33, bits); break; }
        case Kind::Str: h = bytes_hash('s', v.text); break;
        case Kind::Bytes: h = bytes_hash('b', v.text); break;
        case Kind::Global: h = bytes_hash('g', v.text); break;
        case Kind::Tuple:
          h = 0x44;
          for (const auto& it : v.items) {
            uint64_t c;
            if (!it || !hash(*it, c, depth + 1)) return false;
            h = mix(h, c);
          }
          break;
        default: return false;
      }
    }
    v.hash_ = h;
    v.hashed_ = true;
    out = h;
    return true;
  }
  static bool equal(const Value& a, const Value& b, int depth) {
    if (&a == &b) return true;
    if (depth > 64) return false;
    int64_t x = 0, y = 0;
    bool ia = as_integral(a, x), ib = as_integral(b, y);
    if (ia || ib) return ia && ib && x == y;
    if (a.kind != b.kind) return false;
    switch (a.kind) {
      case Kind::None: return true;
      case Kind::Float: return a.f == b.f;
      case Kind::Str: case Kind::Bytes: case Kind::Global: return a.text == b.text;
      case Kind::Tuple:
        if (a.items.size() != b.items.size()) return false;
        for (size_t i = 0; i < a.items.size(); ++i)
          if (!equal(*a.items[i], *b.items[i], depth + 1)) return false;
        return true;
      default: return false;
    }
  }
};

const Value* Value::get(const std::string& key) const {
  if (kind != Kind::Dict) return nullptr;
  if (index_.size() == entries.size()) {
    auto range = index_.equal_range(KeyOps::bytes_hash('s', key));
    for (auto it = range.first; it != range.second; ++it) {
      const Value& k = *entries[it->second].first;
      if (k.kind == Kind::Str && k.text == key) return entries[it->second].second.get();
    }
    return nullptr;
  }
  for (const auto& e : entries)  // entries were edited by hand: scan
    if (e.first && e.first->kind == Kind::Str && e.first->text == key) return e.second.get();
  return nullptr;
}

void Value::set(ValuePtr key, ValuePtr value) {
  if (kind != Kind::Dict) throw Error("pickle: setitem on a " + std::string(kind_name(kind)));
  uint64_t h;
  if (!key || !KeyOps::hash(*key, h, 0))
    throw Error("pickle: unhashable dict key (" + (key ? key->describe() : std::string("null")) + ")");
  if (index_.size() != entries.size()) {  // rebuild after hand edits
    index_.clear();
    for (size_t i = 0; i < entries.size(); ++i) {
      uint64_t eh;
      if (entries[i].first && KeyOps::hash(*entries[i].first, eh, 0)) index_.emplace(eh, i);
    }
    if (index_.size() != entries.size()) throw Error("pickle: dict holds an unhashable key");
  }
  auto range = index_.equal_range(h);
  for (auto it = range.first; it != range.second; ++it) {
    if (KeyOps::equal(*entries[it->second].first, *key, 0)) {
      entries[it->second].second = std::move(value);
      return;
    }
  }
  index_.emplace(h, entries.size());
  entries.emplace_back(std::move(key), std::move(value));
}

double Value::as_double() const {
  switch (kind) {
    case Kind::Bool: return b ? 1.0 : 0.0;
    case Kind::Int: return static_cast<double>(i);
    case Kind::Float: return f;
    case Kind::Array:
      if (array.numel() == 1) return array.at(0);
      break;
    default: break;
  }
  throw Error("pickle: expected a number, got " + describe());
}

int64_t Value::as_int() const {
  if (kind == Kind::Int) return i;
  if (kind == Kind::Bool) return b ? 1 : 0;
  if (kind == Kind::Array && array.numel() == 1 && !dtype_is_float(array.dtype))
    return static_cast<int64_t>(array.at(0));
  throw Error("pickle: expected an int, got " + describe());
}

std::string Value::describe() const {
  switch (kind) {
    case Kind::None: return "None";
    case Kind::Bool: return b ? "True" : "False";
    case Kind::Int: return "int " + std::to_string(i);
    case Kind::Float: { std::ostringstream os; os << "float " << f; return os.str(); }
    case Kind::Str: return "str '" + text.substr(0, 40) + "'";
    case Kind::Bytes: return "bytes(" + std::to_string(text.size()) + ")";
    case Kind::List: case Kind::Tuple: case Kind::Set:
      return std::string(kind_name(kind)) + "(" + std::to_string(items.size()) + ")";
    case Kind::Dict: return "dict(" + std::to_string(entries.size()) + ")";
    case Kind::Array: return std::string("ndarray ") + dtype_name(array.dtype) + array.shape_str();
    case Kind::Global: return "global " + text;
    case Kind::Object: return "object " + text;
    case Kind::Dtype: return "dtype " + text;
    case Kind::PersId: return "persid";
  }
  return "?";
}

}  // namespace codetalker::io::pickle
