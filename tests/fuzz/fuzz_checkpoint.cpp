// libFuzzer target: torch.save zip checkpoints (zip parsing, storages, views).
#include <cstddef>
#include <cstdint>

#include "codetalker/io/checkpoint.h"
#include "codetalker/io/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    codetalker::io::Checkpoint c = codetalker::io::read_checkpoint_full_bytes(data, size, "fuzz");
    double s = 0;
    for (const auto& kv : c.tensors)
      if (kv.second.numel() > 0 && kv.second.numel() < 4096) s += kv.second.at(kv.second.numel() - 1);
    (void)s;
    (void)codetalker::io::select_tensors(*c.root, "fuzz");
  } catch (const codetalker::Error&) {
  }
  return 0;
}
