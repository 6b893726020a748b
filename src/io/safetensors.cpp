#include "codetalker/io/safetensors.h"

#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>
#include <set>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/reading.h"

namespace codetalker::io {

namespace {

const std::pair<const char*, DType> kTypes[] = {
    {"BOOL", DType::Bool}, {"U8", DType::U8},   {"I8", DType::I8},   {"U16", DType::U16},
    {"I16", DType::I16},   {"U32", DType::U32}, {"I32", DType::I32}, {"U64", DType::U64},
    {"I64", DType::I64},   {"F16", DType::F16}, {"BF16", DType::BF16}, {"F32", DType::F32},
    {"F64", DType::F64}};

constexpr uint64_t kMaxHeader = 100u << 20;

Safetensors parse(std::shared_ptr<const uint8_t> buf, uint64_t size, const std::string& name) {
  auto fail = [&](const std::string& what) { throw FormatError(name, "safetensors: " + what); };
  const uint8_t* d = buf.get();
  if (size < 8) fail("file too small");
  uint64_t hlen = 0;
  for (int i = 0; i < 8; ++i) hlen |= static_cast<uint64_t>(d[i]) << (8 * i);
  if (hlen > kMaxHeader || hlen > size - 8) fail("header length " + std::to_string(hlen) + " exceeds the file");
  nlohmann::json h;
  try {
    h = nlohmann::json::parse(d + 8, d + 8 + hlen);
  } catch (const std::exception& e) {
    fail(std::string("bad JSON header: ") + e.what());
  }
  if (!h.is_object()) fail("header is not a JSON object");
  const uint64_t base = 8 + hlen, body = size - base;
  Safetensors out;
  struct Item {
    uint64_t begin, end;
    std::string name;
    Array a;
  };
  std::vector<Item> items;
  for (auto it = h.begin(); it != h.end(); ++it) {
    const std::string& key = it.key();
    const nlohmann::json& v = it.value();
    if (key == "__metadata__") {
      if (!v.is_object()) fail("__metadata__ is not an object");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) fail("__metadata__ value of '" + m.key() + "' is not a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets"))
      fail("tensor '" + key + "' lacks dtype/shape/data_offsets");
    const auto& jt = v["dtype"];
    const auto& js = v["shape"];
    const auto& jo = v["data_offsets"];
    if (!jt.is_string()) fail("tensor '" + key + "': dtype is not a string");
    std::string ts = jt.get<std::string>();
    bool found = false;
    DType dt = DType::F32;
    for (const auto& t : kTypes)
      if (ts == t.first) { dt = t.second; found = true; }
    if (!found) fail("tensor '" + key + "': unsupported dtype " + ts);
    if (!js.is_array() || js.size() > 64) fail("tensor '" + key + "': bad shape");
    std::vector<int64_t> shape;
    uint64_t numel = 1;
    for (const auto& x : js) {
      if (!x.is_number_unsigned()) fail("tensor '" + key + "': shape holds a non-natural number");
      uint64_t s = x.get<uint64_t>();
      if (s > (uint64_t(1) << 62) || (s && numel > (uint64_t(1) << 62) / s)) fail("tensor '" + key + "': shape too large");
      numel *= s;
      shape.push_back(static_cast<int64_t>(s));
    }
    if (!jo.is_array() || jo.size() != 2 || !jo[0].is_number_unsigned() || !jo[1].is_number_unsigned())
      fail("tensor '" + key + "': data_offsets must be two naturals");
    uint64_t b = jo[0].get<uint64_t>(), e = jo[1].get<uint64_t>();
    if (b > e || e > body) fail("tensor '" + key + "': data_offsets [" + std::to_string(b) + ", " + std::to_string(e) +
                                "] outside the " + std::to_string(body) + "-byte data section");
    size_t item = dtype_size(dt);
    if (numel > (e - b) / item || numel * item != e - b)
      fail("tensor '" + key + "': " + std::to_string(e - b) + " bytes for " + std::to_string(numel) +
           " elements of " + ts);
    Array a;
    a.dtype = dt;
    a.shape = shape;
    a.strides = contiguous_strides(shape);
    a.storage_bytes = static_cast<size_t>(e - b);
    const uint8_t* p = d + base + b;
    if (reinterpret_cast<uintptr_t>(p) % item != 0) {
      std::shared_ptr<uint8_t> c(new uint8_t[a.storage_bytes ? a.storage_bytes : 1], std::default_delete<uint8_t[]>());
      if (a.storage_bytes) std::memcpy(c.get(), p, a.storage_bytes);
      a.data = c;
    } else {
      a.data = std::shared_ptr<const uint8_t>(buf, p);
    }
    items.push_back({b, e, key, std::move(a)});
  }
  std::sort(items.begin(), items.end(), [](const Item& x, const Item& y) {
    return x.begin != y.begin ? x.begin < y.begin : x.end < y.end;
  });
  uint64_t pos = 0;
  for (const auto& it : items) {
    if (it.begin < pos) fail("tensor '" + it.name + "' overlaps the previous tensor");
    if (it.begin > pos) fail("gap in the data section before tensor '" + it.name + "'");
    pos = it.end;
  }
  if (pos != body) fail("data section has " + std::to_string(body - pos) + " trailing bytes");
  for (auto& it : items) out.tensors.emplace_back(std::move(it.name), std::move(it.a));
  return out;
}

}  // namespace

Safetensors read_safetensors(const std::string& path) {
  MappedFile m = map_file(path);
  return guard_reading(path, [&] { return parse(m.data, m.size, path); });
}

Safetensors read_safetensors_bytes(const uint8_t* data, size_t size, const std::string& name) {
  std::shared_ptr<uint8_t> c(new uint8_t[size ? size : 1], std::default_delete<uint8_t[]>());
  if (size) std::memcpy(c.get(), data, size);
  return guard_reading(name, [&] { return parse(c, size, name); });
}

void write_safetensors(const std::string& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata) {
  nlohmann::ordered_json h = nlohmann::ordered_json::object();
  if (!metadata.empty()) {
    nlohmann::ordered_json m = nlohmann::ordered_json::object();
    for (const auto& kv : metadata) m[kv.first] = kv.second;
    h["__metadata__"] = m;
  }
  std::set<std::string> names;
  std::vector<Array> data;
  uint64_t off = 0;
  for (const auto& kv : tensors) {
    if (kv.first == "__metadata__" || !names.insert(kv.first).second)
      throw Error(path + ": duplicate or reserved tensor name '" + kv.first + "'");
    const char* ts = nullptr;
    for (const auto& t : kTypes)
      if (t.second == kv.second.dtype) ts = t.first;
    Array c = kv.second.contiguous();
    nlohmann::ordered_json e;
    e["dtype"] = ts;
    e["shape"] = c.shape;
    e["data_offsets"] = {off, off + c.nbytes()};
    off += c.nbytes();
    h[kv.first] = e;
    data.push_back(std::move(c));
  }
  std::string hs = h.dump();
  while ((8 + hs.size()) % 8) hs += ' ';  // pad (as the reference writer does)
  write_file_atomic(path, [&](std::FILE* f) {
    uint8_t len[8];
    for (int i = 0; i < 8; ++i) len[i] = static_cast<uint8_t>((static_cast<uint64_t>(hs.size()) >> (8 * i)) & 0xFF);
    if (std::fwrite(len, 1, 8, f) != 8 || std::fwrite(hs.data(), 1, hs.size(), f) != hs.size())
      throw Error(path + ": write failed");
    for (const auto& a : data)
      if (a.nbytes() && std::fwrite(a.bytes(), 1, a.nbytes(), f) != a.nbytes()) throw Error(path + ": write failed");
  });
}

}  // namespace codetalker::io
