// Parsing a .glb back in tests, independently of the writer: the header, the JSON and BIN
// chunks, float and index accessors, accessor bounds against the data.
#pragma once

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace codetalker::test {

using json = nlohmann::json;

inline uint32_t u32(const std::string& b, size_t at) {
  uint32_t v;
  std::memcpy(&v, b.data() + at, 4);
  return v;
}

// A parsed .glb: the JSON document and the binary chunk.
struct Glb {
  json doc;
  std::string bin;

  // The floats of accessor `i` (tightly packed FLOAT accessors, as the writer makes them).
  std::vector<float> floats(int i) const {
    const json& a = doc["accessors"][size_t(i)];
    EXPECT_EQ(a["componentType"], 5126);
    const json& v = doc["bufferViews"][a["bufferView"].get<size_t>()];
    const size_t comps = a["type"] == "SCALAR" ? 1 : a["type"] == "VEC3" ? 3 : 4;
    const size_t n = a["count"].get<size_t>() * comps, off = v["byteOffset"].get<size_t>() + a.value("byteOffset", 0u);
    EXPECT_EQ(v["byteLength"].get<size_t>(), n * 4);
    EXPECT_LE(off + n * 4, bin.size());
    std::vector<float> out(n);
    std::memcpy(out.data(), bin.data() + off, n * 4);
    return out;
  }
  std::vector<uint32_t> indices(int i) const {
    const json& a = doc["accessors"][size_t(i)];
    const json& v = doc["bufferViews"][a["bufferView"].get<size_t>()];
    const size_t n = a["count"].get<size_t>(), off = v["byteOffset"].get<size_t>();
    std::vector<uint32_t> out(n);
    for (size_t k = 0; k < n; ++k) {
      if (a["componentType"] == 5123) {
        uint16_t x;
        std::memcpy(&x, bin.data() + off + 2 * k, 2);
        out[k] = x;
      } else {
        EXPECT_EQ(a["componentType"], 5125);
        std::memcpy(&out[k], bin.data() + off + 4 * k, 4);
      }
    }
    return out;
  }
};

inline Glb parse(const std::string& b) {
  Glb g;
  EXPECT_GE(b.size(), 28u);
  EXPECT_EQ(u32(b, 0), 0x46546C67u);  // "glTF"
  EXPECT_EQ(u32(b, 4), 2u);
  EXPECT_EQ(u32(b, 8), b.size());
  const uint32_t json_len = u32(b, 12);
  EXPECT_EQ(u32(b, 16), 0x4E4F534Au);  // JSON
  EXPECT_EQ(json_len % 4, 0u);
  g.doc = json::parse(b.substr(20, json_len));
  const size_t bin_at = 20 + json_len;
  const uint32_t bin_len = u32(b, bin_at);
  EXPECT_EQ(u32(b, bin_at + 4), 0x004E4942u);  // BIN
  EXPECT_EQ(bin_len % 4, 0u);
  EXPECT_EQ(bin_at + 8 + bin_len, b.size());
  g.bin = b.substr(bin_at + 8, bin_len);
  EXPECT_EQ(g.doc["buffers"][0]["byteLength"].get<size_t>(), g.bin.size());
  EXPECT_EQ(g.doc["asset"]["version"], "2.0");
  return g;
}

// Accessor min/max must equal the data's (the validator checks this too).
inline void expect_bounds(const Glb& g, int i) {
  const json& a = g.doc["accessors"][size_t(i)];
  ASSERT_TRUE(a.contains("min") && a.contains("max")) << "accessor " << i;
  const std::vector<float> v = g.floats(i);
  const size_t comps = a["min"].size();
  for (size_t c = 0; c < comps; ++c) {
    float lo = INFINITY, hi = -INFINITY;
    for (size_t k = c; k < v.size(); k += comps) lo = std::min(lo, v[k]), hi = std::max(hi, v[k]);
    EXPECT_EQ(a["min"][c].get<double>(), double(lo)) << "accessor " << i << " component " << c;
    EXPECT_EQ(a["max"][c].get<double>(), double(hi)) << "accessor " << i << " component " << c;
  }
}

}  // namespace codetalker::test
