// A safe pickle reader (protocols 0-5) and a small protocol-2 writer.
//
// The reader is a pickle VM that never executes code: it builds an inert tree
// of Values. A fixed set of globals is interpreted (collections.OrderedDict,
// numpy array/dtype/scalar reconstruction, _codecs.encode, builtins
// set/frozenset/bytearray, copyreg._reconstructor); the caller may allow more
// globals as inert placeholders or hand their calls to a callback. Any other
// global is a FormatError naming "module.name". Strings from Python-2 pickles
// (STRING/BINSTRING) are decoded as latin1, like pickle.load(encoding='latin1').
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "codetalker/io/array.h"

namespace codetalker::io::pickle {

enum class Kind : uint8_t {
  None, Bool, Int, Float, Str, Bytes, List, Tuple, Dict, Set,
  Array,    // numpy ndarray / numpy scalar (0-d) / torch tensor
  Global,   // a reference to an allowed global: text = "module.name"
  Object,   // inert result of calling an allowed global: text = name, items = args, state
  Dtype,    // numpy.dtype: text = type code ("f4"), integer = byte-order char
  PersId,   // writer only: a BINPERSID of items[0]
};

struct Value;
using ValuePtr = std::shared_ptr<Value>;

struct Value {
  Kind kind = Kind::None;
  bool b = false;
  int64_t i = 0;
  double f = 0.0;
  std::string text;                                    // Str (UTF-8), Bytes, Global/Object/Dtype name
  std::vector<ValuePtr> items;                         // List, Tuple, Set, Object args, PersId
  std::vector<std::pair<ValuePtr, ValuePtr>> entries;  // Dict (insertion order), Object dict items
  ValuePtr state;                                      // BUILD state: Object state, Dict attributes (may be null)
  io::Array array;                                     // Array
  bool ordered = false;                                // Dict: came from / write as OrderedDict

  static ValuePtr of_kind(Kind k);  // empty: its items / fields are the caller's to fill
  static ValuePtr none();
  static ValuePtr boolean(bool v);
  static ValuePtr integer(int64_t v);
  static ValuePtr real(double v);
  static ValuePtr str(std::string v);
  static ValuePtr bytes(std::string v);
  static ValuePtr list(std::vector<ValuePtr> v = {});
  static ValuePtr tuple(std::vector<ValuePtr> v = {});
  static ValuePtr dict(bool ordered = false);
  static ValuePtr global(std::string qualname);
  static ValuePtr object(std::string qualname, std::vector<ValuePtr> args);
  static ValuePtr ndarray(io::Array a);
  static ValuePtr persid(ValuePtr pid);

  bool is(Kind k) const { return kind == k; }
  // Dict: the value for a str key, or nullptr.
  const Value* get(const std::string& key) const;
  // Dict: sets key (replacing an equal key in place). Throws Error for unhashable keys.
  void set(ValuePtr key, ValuePtr value);
  void set(const std::string& key, ValuePtr value) { set(str(key), std::move(value)); }
  // Int/Bool/Float/0-d Array as a number; throws Error otherwise.
  double as_double() const;
  int64_t as_int() const;
  // A short description for error messages: "int 3", "dict(2)", "global os.system".
  std::string describe() const;

 private:
  friend struct KeyOps;
  std::unordered_multimap<uint64_t, size_t> index_;  // Dict: key hash -> position in entries
  mutable uint64_t hash_ = 0;                        // cached hash of this value as a key
  mutable bool hashed_ = false;
};

const char* kind_name(Kind k);

struct LoadOptions {
  // Extra globals ("module.name") to accept. Calling one (REDUCE, NEWOBJ, ...)
  // gives an inert Kind::Object unless `on_call` returns a replacement.
  std::set<std::string> allowed_globals;
  std::function<ValuePtr(const std::string& qualname, const std::vector<ValuePtr>& args)> on_call;
  // PERSID / BINPERSID: maps the persistent id to a value. Unset: FormatError.
  std::function<ValuePtr(const ValuePtr& pid)> persistent_load;
  // Allocation budget for everything the VM builds (values, strings, arrays, container
  // slots), charged at each copy: 0 = 64 MiB + 32 x the pickle's size. A pickle that asks for
  // more (e.g. bytes() of one memoised blob called over and over) is a FormatError.
  uint64_t max_bytes = 0;
  size_t max_stack = size_t(1) << 20;
  size_t max_memo = size_t(1) << 22;
  int max_depth = 256;  // nesting depth of the resulting tree
};

// Unpickles `size` bytes. `name` (a path, or a label) prefixes error messages.
ValuePtr loads(const uint8_t* data, size_t size, const std::string& name, const LoadOptions& opts = {});
ValuePtr load(const std::string& path, const LoadOptions& opts = {});

// A pickled dict of str -> numpy array (e.g. templates.pkl), arrays as stored.
std::map<std::string, io::Array> load_array_dict(const std::string& path);
std::map<std::string, io::Array> load_array_dict_bytes(const uint8_t* data, size_t size,
                                                       const std::string& name);

// Protocol-2 pickle of a Value tree. Dicts with `ordered` become
// collections.OrderedDict; Bytes become _codecs.encode(str, 'latin1') (read
// by Python 3 with any encoding); Arrays become numpy arrays
// (numpy.core.multiarray._reconstruct, as numpy itself writes them);
// Object = GLOBAL + args + REDUCE (+ BUILD state); PersId = BINPERSID.
std::string dumps(const Value& v);
// A pickle of dict str -> ndarray readable by Python's pickle.load (atomic write).
void save_array_dict(const std::string& path, const std::map<std::string, io::Array>& arrays);

}  // namespace codetalker::io::pickle
