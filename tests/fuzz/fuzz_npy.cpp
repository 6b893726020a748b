// libFuzzer target: .npy decoding must either succeed or raise codetalker::Error.
#include <cstddef>
#include <cstdint>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    codetalker::io::Array a = codetalker::io::read_npy_bytes(data, size, "fuzz.npy");
    if (a.numel() > 0 && a.numel() < 4096) (void)a.to_doubles();  // touch every element
    if (a.dtype != codetalker::io::DType::BF16 && a.nbytes() < (1u << 20)) {
      std::vector<uint8_t> again = codetalker::io::npy_bytes(a);  // re-encode and decode again
      (void)codetalker::io::read_npy_bytes(again.data(), again.size(), "again.npy");
    }
  } catch (const codetalker::Error&) {
  }
  return 0;
}
