// libFuzzer target: safetensors headers and offsets.
#include <cstddef>
#include <cstdint>

#include "codetalker/io/error.h"
#include "codetalker/io/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    codetalker::io::Safetensors s = codetalker::io::read_safetensors_bytes(data, size, "fuzz");
    double acc = 0;
    for (const auto& kv : s.tensors)
      if (kv.second.numel() > 0 && kv.second.numel() < 4096) acc += kv.second.at(kv.second.numel() - 1);
    (void)acc;
  } catch (const codetalker::Error&) {
  }
  return 0;
}
