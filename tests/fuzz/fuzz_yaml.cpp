// libFuzzer target: Config::from_string must either succeed or throw a
// codetalker::Error; a parsed config must survive to_yaml -> from_string with
// the same keys and values (checked when all its text is printable ASCII).
#include <cstdint>
#include <cstdlib>
#include <string>

#include "codetalker/io/config.h"
#include "codetalker/io/error.h"

using namespace codetalker::io;

namespace {

bool ascii(const ConfigValue& v) {
  for (unsigned char c : v.s) if (c < 0x20 || c > 0x7e) return false;
  for (const auto& e : v.list) if (!ascii(e)) return false;
  for (const auto& kv : v.map) {
    for (unsigned char c : kv.first) if (c < 0x20 || c > 0x7e) return false;
    if (!ascii(kv.second)) return false;
  }
  return true;
}

bool ascii_key(const std::string& s) {
  for (unsigned char c : s) if (c < 0x20 || c > 0x7e) return false;
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  if (size < 4096) {
    try {
      (void)parse_python_literal(text);
    } catch (const codetalker::Error&) {
    }
  }
  Config c;
  try {
    c = Config::from_string(text, "fuzz.yaml");
  } catch (const codetalker::Error&) {
    return 0;
  }
  bool printable = true;
  for (const auto& k : c.keys()) {
    printable = printable && ascii_key(k) && ascii_key(c.section_of(k)) && ascii(c.get(k));
    c.require(k, ConfigType::Any);
  }
  const std::string out = c.to_yaml();
  if (!printable) return 0;
  Config r;
  try {
    r = Config::from_string(out, "roundtrip.yaml");
  } catch (const codetalker::Error& e) {
    if (c.keys().empty()) return 0;  // every section was empty: nothing is written
    std::fprintf(stderr, "round trip failed: %s\n---\n%s---\n", e.what(), out.c_str());
    std::abort();
  }
  for (const auto& k : c.keys()) {
    if (!r.has(k) || r.get(k) != c.get(k) || r.section_of(k) != c.section_of(k)) {
      std::fprintf(stderr, "round trip changed key %s: %s -> %s\n---\n%s---\n", k.c_str(), c.get(k).repr().c_str(),
                   r.has(k) ? r.get(k).repr().c_str() : "(missing)", out.c_str());
      std::abort();
    }
  }
  return 0;
}
