#include "codetalker/io/checkpoint.h"

#include <cstring>
#include <map>
#include <unordered_map>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/zip.h"
#include "codetalker/io/reading.h"

namespace codetalker::io {

namespace pk = pickle;

namespace {

const std::string kStorageTag = "torch.storage";

struct StorageType {
  const char* name;
  DType dtype;
};
const StorageType kStorageTypes[] = {
    {"torch.FloatStorage", DType::F32},   {"torch.DoubleStorage", DType::F64},
    {"torch.HalfStorage", DType::F16},    {"torch.BFloat16Storage", DType::BF16},
    {"torch.LongStorage", DType::I64},    {"torch.IntStorage", DType::I32},
    {"torch.ShortStorage", DType::I16},   {"torch.CharStorage", DType::I8},
    {"torch.ByteStorage", DType::U8},     {"torch.BoolStorage", DType::Bool},
    {"torch.storage.UntypedStorage", DType::U8}, {"torch.UntypedStorage", DType::U8},
};

const std::map<std::string, DType>& torch_dtypes() {
  static const std::map<std::string, DType> m = {
      {"torch.float32", DType::F32}, {"torch.float", DType::F32},   {"torch.float64", DType::F64},
      {"torch.double", DType::F64},  {"torch.float16", DType::F16}, {"torch.half", DType::F16},
      {"torch.bfloat16", DType::BF16}, {"torch.int64", DType::I64}, {"torch.long", DType::I64},
      {"torch.int32", DType::I32},   {"torch.int", DType::I32},     {"torch.int16", DType::I16},
      {"torch.short", DType::I16},   {"torch.int8", DType::I8},     {"torch.uint8", DType::U8},
      {"torch.bool", DType::Bool}};
  return m;
}

const std::set<std::string>& torch_globals() {
  static const std::set<std::string> s = [] {
    std::set<std::string> g = {
        "torch._utils._rebuild_tensor_v2", "torch._utils._rebuild_tensor",
        "torch._utils._rebuild_parameter", "torch._utils._rebuild_parameter_with_state",
        "torch.storage.TypedStorage", "torch.Size", "torch.device", "argparse.Namespace",
        "torch.nn.parameter.Parameter", "collections.defaultdict"};
    for (const auto& t : kStorageTypes) g.insert(t.name);
    for (const auto& kv : torch_dtypes()) g.insert(kv.first);
    return g;
  }();
  return s;
}

class Loader {
 public:
  Loader(ZipReader zip) : zip_(std::move(zip)), name_(zip_.name()) {}

  pk::ValuePtr load() {
    const ZipEntry* pkl = nullptr;
    for (const auto& e : zip_.entries()) {
      size_t slash = e.name.find('/');
      if (slash != std::string::npos && e.name.compare(slash, std::string::npos, "/data.pkl") == 0) {
        pkl = &e;
        prefix_ = e.name.substr(0, slash + 1);
        break;
      }
    }
    if (!pkl) throw FormatError(name_, "not a PyTorch checkpoint: no <archive>/data.pkl entry");
    if (pkl->size > (uint64_t(1) << 31)) throw FormatError(name_, "data.pkl is too large");
    Blob b = zip_.read(*pkl);
    pk::LoadOptions o;
    o.allowed_globals = torch_globals();
    o.persistent_load = [this](const pk::ValuePtr& pid) { return storage(pid); };
    o.on_call = [this](const std::string& q, const std::vector<pk::ValuePtr>& a) { return call(q, a); };
    return pk::loads(b.data.get(), static_cast<size_t>(b.size), name_ + ":" + pkl->name, o);
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { throw FormatError(name_, what); }

  pk::ValuePtr storage(const pk::ValuePtr& pid) {
    if (pid->kind != pk::Kind::Tuple || pid->items.size() < 5 || pid->items[0]->kind != pk::Kind::Str ||
        pid->items[0]->text != "storage")
      fail("unsupported persistent id " + pid->describe());
    const auto& it = pid->items;
    if (it[1]->kind != pk::Kind::Global) fail("storage type is not a global");
    DType dt = DType::U8;
    bool found = false;
    for (const auto& t : kStorageTypes)
      if (it[1]->text == t.name) { dt = t.dtype; found = true; }
    if (!found) fail("unsupported storage type " + it[1]->text);
    if (it[2]->kind != pk::Kind::Str) fail("storage key is not a str");
    if (it[4]->kind != pk::Kind::Int || it[4]->i < 0) fail("bad storage size");
    const std::string& key = it[2]->text;
    auto c = cache_.find(key);
    if (c != cache_.end()) {
      if (c->second->array.dtype != dt) fail("storage " + key + " used with two dtypes");
      return c->second;
    }
    std::string entry = prefix_ + "data/" + key;
    const ZipEntry* e = zip_.find(entry);
    if (!e) fail("missing storage record '" + entry + "'");
    uint64_t numel = static_cast<uint64_t>(it[4]->i);
    size_t item = dtype_size(dt);
    // torch.save writes exactly numel * itemsize bytes: anything else is refused before reading
    // (or inflating) the entry.
    if (numel > e->size / item || e->size != numel * item)
      fail("storage '" + entry + "' holds " + std::to_string(e->size) + " bytes, " + std::to_string(numel) +
           " elements of " + dtype_name(dt) + " expected");
    Blob b = zip_.read(*e);
    Array a;
    a.dtype = dt;
    a.shape = {static_cast<int64_t>(numel)};
    a.strides = {1};
    a.storage_bytes = static_cast<size_t>(numel * item);
    if (reinterpret_cast<uintptr_t>(b.data.get()) % item != 0) {
      std::shared_ptr<uint8_t> copy(new uint8_t[a.storage_bytes ? a.storage_bytes : 1], std::default_delete<uint8_t[]>());
      if (a.storage_bytes) std::memcpy(copy.get(), b.data.get(), a.storage_bytes);
      a.data = copy;
    } else {
      a.data = b.data;
    }
    auto v = pk::Value::ndarray(std::move(a));
    v->text = kStorageTag;
    cache_[key] = v;
    return v;
  }

  std::vector<int64_t> ints(const pk::ValuePtr& v, const char* what) {
    if (v->kind != pk::Kind::Tuple && v->kind != pk::Kind::List) fail(std::string(what) + " is not a tuple");
    std::vector<int64_t> out;
    for (const auto& x : v->items) {
      if (x->kind != pk::Kind::Int) fail(std::string(what) + " holds a non-int");
      out.push_back(x->i);
    }
    return out;
  }

  pk::ValuePtr call(const std::string& q, const std::vector<pk::ValuePtr>& a) {
    if (q == "torch._utils._rebuild_tensor_v2" || q == "torch._utils._rebuild_tensor") {
      if (a.size() < 4) fail(q + ": expected (storage, offset, size, stride, ...)");
      const pk::ValuePtr& st = a[0];
      if (st->kind != pk::Kind::Array || st->text != kStorageTag) fail(q + ": first argument is not a storage");
      if (a[1]->kind != pk::Kind::Int) fail(q + ": offset is not an int");
      std::vector<int64_t> size = ints(a[2], "tensor size"), stride = ints(a[3], "tensor stride");
      if (size.size() != stride.size() || size.size() > 64) fail(q + ": size and stride disagree");
      int64_t off = a[1]->i;
      const Array& s = st->array;
      int64_t cap = s.shape[0];
      if (off < 0) fail(q + ": negative storage offset");
      int64_t numel = 1, last = off;
      for (size_t i = 0; i < size.size(); ++i) {
        if (size[i] < 0 || stride[i] < 0) fail(q + ": negative size or stride");
        if (__builtin_mul_overflow(numel, size[i], &numel)) fail(q + ": tensor too large");
      }
      if (numel > 0) {
        for (size_t i = 0; i < size.size(); ++i) {
          int64_t span;
          if (__builtin_mul_overflow(size[i] - 1, stride[i], &span) || __builtin_add_overflow(last, span, &last))
            fail(q + ": tensor view too large");
        }
        if (last >= cap)
          fail(q + ": tensor view (offset " + std::to_string(off) + ", last element " + std::to_string(last) +
               ") exceeds its storage of " + std::to_string(cap) + " elements");
      }
      Array t = s;
      t.shape = size;
      t.strides = stride;
      t.offset = off;
      return pk::Value::ndarray(std::move(t));
    }
    if (q == "torch._utils._rebuild_parameter" || q == "torch._utils._rebuild_parameter_with_state") {
      if (a.empty() || a[0]->kind != pk::Kind::Array) fail(q + ": expected a tensor");
      return a[0];
    }
    return nullptr;  // inert placeholder
  }

  ZipReader zip_;
  std::string name_;
  std::string prefix_;
  std::unordered_map<std::string, pk::ValuePtr> cache_;
};

const char* storage_name(DType t) {
  switch (t) {
    case DType::F32: return "torch.FloatStorage";
    case DType::F64: return "torch.DoubleStorage";
    case DType::F16: return "torch.HalfStorage";
    case DType::BF16: return "torch.BFloat16Storage";
    case DType::I64: return "torch.LongStorage";
    case DType::I32: return "torch.IntStorage";
    case DType::I16: return "torch.ShortStorage";
    case DType::I8: return "torch.CharStorage";
    case DType::U8: return "torch.ByteStorage";
    case DType::Bool: return "torch.BoolStorage";
    default: return nullptr;
  }
}

bool is_legacy(const uint8_t* d, size_t n) {
  static const uint8_t magic[] = {0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
  if (n >= sizeof magic && std::memcmp(d, magic, sizeof magic) == 0) return true;
  return n >= 262 && std::memcmp(d + 257, "ustar", 5) == 0;  // the even older tar format
}

Checkpoint finish(ZipReader zip) {
  const std::string name = zip.name();
  Loader l(std::move(zip));
  Checkpoint c;
  c.root = l.load();
  // All tensors, for the rich API.
  CheckpointOptions all;
  all.key = "\x01";  // sentinel: the root itself
  c.tensors = select_tensors(*c.root, name, all);
  return c;
}

Checkpoint open_checkpoint(std::shared_ptr<const uint8_t> data, uint64_t size, const std::string& name) {
  if (size >= 4 && std::memcmp(data.get(), "PK\x03\x04", 4) != 0 && is_legacy(data.get(), static_cast<size_t>(size)))
    throw FormatError(name, "legacy torch.save format; re-save with torch>=1.6");
  return guard_reading(name, [&] { return finish(ZipReader::from_memory(std::move(data), size, name)); });
}

// A bound on the nodes a walk of the unpickled tree visits: the tree may share sub-trees
// (a DAG), so a walk can be exponentially longer than the pickle; past the bound it is an error.
struct WalkBudget {
  // Every name built while walking is charged (not only the tensors' own): a deep chain
  // of shared sub-trees otherwise builds long prefixes at every node within the node budget.
  // Released checkpoints hold ~500 names of ~60 bytes.
  static constexpr uint64_t kNodes = uint64_t(1) << 17, kKeyBytes = uint64_t(1) << 24;
  const std::string& name;
  uint64_t nodes = 0, key_bytes = 0;
  void visit() {
    if (++nodes > kNodes)
      throw FormatError(name, "checkpoint structure too large to walk (more than " + std::to_string(kNodes) +
                                  " nodes, e.g. through shared sub-trees)");
  }
  void key(const std::string& k) {
    if ((key_bytes += k.size()) > kKeyBytes)
      throw FormatError(name, "checkpoint names exceed " + std::to_string(kKeyBytes >> 20) +
                                  " MiB while walking it (deeply nested or shared sub-trees)");
  }
};

void flatten(const pk::Value& v, const std::string& prefix, TensorMap& out, bool strip, int depth, WalkBudget& w) {
  if (depth > 300) return;
  w.visit();
  auto join = [&](const std::string& k) {
    std::string joined = prefix.empty() ? k : prefix + "." + k;
    w.key(joined);
    return joined;
  };
  if (v.kind == pk::Kind::Array) {
    if (v.text == kStorageTag) return;
    std::string k = prefix;
    if (strip && k.compare(0, 7, "module.") == 0) k = k.substr(7);
    out.emplace_back(std::move(k), v.array);
  } else if (v.kind == pk::Kind::Dict) {
    for (const auto& e : v.entries) {
      std::string k;
      if (e.first->kind == pk::Kind::Str) k = e.first->text;
      else if (e.first->kind == pk::Kind::Int) k = std::to_string(e.first->i);
      else continue;
      flatten(*e.second, join(k), out, strip, depth + 1, w);
    }
  } else if (v.kind == pk::Kind::List || v.kind == pk::Kind::Tuple) {
    for (size_t i = 0; i < v.items.size(); ++i) flatten(*v.items[i], join(std::to_string(i)), out, strip, depth + 1, w);
  }
}

bool holds_tensor(const pk::Value* v, WalkBudget& w) {
  if (!v || v->kind != pk::Kind::Dict) return false;
  w.visit();
  for (const auto& e : v->entries)
    if (e.second->kind == pk::Kind::Array || (e.second->kind == pk::Kind::Dict && holds_tensor(e.second.get(), w)))
      return true;
  return false;
}

}  // namespace

TensorMap select_tensors(const pk::Value& root, const std::string& name, const CheckpointOptions& opts) {
  const pk::Value* at = &root;
  if (opts.key == "\x01") {
    // whole tree
  } else if (!opts.key.empty()) {
    size_t start = 0;
    while (true) {
      size_t dot = opts.key.find('.', start);
      std::string part = opts.key.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
      const pk::Value* next = at->get(part);
      // A key that itself contains dots.
      if (!next && dot != std::string::npos) {
        next = at->get(opts.key.substr(start));
        dot = std::string::npos;
      }
      if (!next) throw FormatError(name, "checkpoint has no entry '" + opts.key + "'");
      at = next;
      if (dot == std::string::npos) break;
      start = dot + 1;
    }
  } else {
    if (root.kind != pk::Kind::Dict) throw FormatError(name, "checkpoint holds a " + root.describe() + ", not a dict");
    WalkBudget probe{name};
    if (holds_tensor(root.get("state_dict"), probe)) at = root.get("state_dict");
    else if (holds_tensor(root.get("model"), probe)) at = root.get("model");
  }
  if (at->kind != pk::Kind::Dict && opts.key != "\x01")
    throw FormatError(name, "checkpoint entry '" + opts.key + "' is a " + at->describe() + ", not a dict");
  TensorMap out;
  WalkBudget walk{name};
  flatten(*at, "", out, opts.strip_module_prefix, 0, walk);
  return out;
}

Checkpoint read_checkpoint_full(const std::string& path) {
  // Copy-on-write: stored entries become tensors in place (LoadOptions::share_buffers), which
  // training may then update.
  MappedFile m = map_file(path, /*copy_on_write=*/true);
  return open_checkpoint(m.data, m.size, path);
}

TensorMap read_checkpoint(const std::string& path, const CheckpointOptions& opts) {
  Checkpoint c = read_checkpoint_full(path);
  return select_tensors(*c.root, path, opts);
}

Checkpoint read_checkpoint_full_bytes(const uint8_t* data, size_t size, const std::string& name) {
  std::shared_ptr<uint8_t> copy(new uint8_t[size ? size : 1], std::default_delete<uint8_t[]>());
  if (size) std::memcpy(copy.get(), data, size);
  return open_checkpoint(copy, size, name);
}

TensorMap read_checkpoint_bytes(const uint8_t* data, size_t size, const std::string& name,
                                const CheckpointOptions& opts) {
  Checkpoint c = read_checkpoint_full_bytes(data, size, name);
  return select_tensors(*c.root, name, opts);
}

// ---------------------------------------------------------------- writer

void write_checkpoint(const std::string& path, const TensorMap& tensors, const std::string& wrap_key,
                      const std::vector<std::pair<std::string, pk::ValuePtr>>& extras) {
  if (wrap_key.empty() && !extras.empty()) throw Error(path + ": checkpoint extras need a wrap_key");
  struct Storage {
    std::string key;
    const uint8_t* data;
    size_t bytes;
  };
  std::vector<Storage> storages;
  std::map<std::pair<const uint8_t*, int>, size_t> by_buffer;  // (buffer, dtype) -> storage index
  std::vector<Array> keep;                                     // contiguous copies we made
  auto sd = pk::Value::dict(true);
  for (const auto& kv : tensors) {
    const Array& a0 = kv.second;
    const char* stype = storage_name(a0.dtype);
    if (!stype) throw Error(path + ": tensor '" + kv.first + "' has dtype " + dtype_name(a0.dtype) + ", which torch cannot store");
    if (!a0.data && a0.numel() > 0) throw Error(path + ": tensor '" + kv.first + "' has no data");
    size_t item = dtype_size(a0.dtype);
    // Keep views of a shared storage as views when the whole storage is valid for this dtype.
    bool view_ok = a0.data && a0.storage_bytes % item == 0 && a0.offset >= 0 && a0.strides.size() == a0.shape.size();
    if (view_ok && a0.numel() > 0) {
      int64_t last = a0.offset;
      for (size_t i = 0; i < a0.shape.size(); ++i) {
        if (a0.strides[i] < 0) view_ok = false;
        last += (a0.shape[i] - 1) * a0.strides[i];
      }
      if (last >= static_cast<int64_t>(a0.storage_bytes / item)) view_ok = false;
    }
    Array a = a0;
    if (!view_ok) {
      a = a0.contiguous();
      if (a.data == a0.data) {  // contiguous() returned *this; make our own copy
        a = Array::zeros(a0.dtype, a0.shape);
        if (a0.nbytes()) std::memcpy(a.mutable_bytes(), a0.bytes(), a0.nbytes());
      }
      keep.push_back(a);
    }
    auto bkey = std::make_pair(a.data.get(), static_cast<int>(a.dtype));
    auto it = by_buffer.find(bkey);
    size_t si;
    if (it == by_buffer.end()) {
      si = storages.size();
      storages.push_back({std::to_string(si), a.data.get(), a.storage_bytes});
      by_buffer[bkey] = si;
    } else {
      si = it->second;
    }
    std::vector<pk::ValuePtr> sz, st;
    for (int64_t d : a.shape) sz.push_back(pk::Value::integer(d));
    for (int64_t d : a.strides) st.push_back(pk::Value::integer(d));
    auto pid = pk::Value::tuple({pk::Value::str("storage"), pk::Value::global(stype), pk::Value::str(storages[si].key),
                                 pk::Value::str("cpu"), pk::Value::integer(static_cast<int64_t>(storages[si].bytes / item))});
    auto t = pk::Value::object("torch._utils._rebuild_tensor_v2",
                               {pk::Value::persid(pid), pk::Value::integer(a.offset), pk::Value::tuple(sz),
                                pk::Value::tuple(st), pk::Value::boolean(false), pk::Value::dict(true)});
    sd->set(kv.first, t);
  }
  pk::ValuePtr root = sd;
  if (!wrap_key.empty()) {
    root = pk::Value::dict(false);
    root->set(wrap_key, sd);
    for (const auto& e : extras) root->set(e.first, e.second ? e.second : pk::Value::none());
  }
  std::string pkl = pk::dumps(*root);
  write_file_atomic(path, [&](std::FILE* f) {
    ZipWriter z(f);
    z.add("archive/data.pkl", pkl.data(), pkl.size());
    z.add("archive/byteorder", "little", 6);
    for (const auto& s : storages) z.add("archive/data/" + s.key, s.data, s.bytes);
    z.add("archive/version", "3\n", 2);
    z.finish();
  });
}

}  // namespace codetalker::io
