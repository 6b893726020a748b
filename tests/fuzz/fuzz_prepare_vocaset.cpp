// libFuzzer target: the raw-VOCASET preparation on hostile inputs. The input is split into
// the four raw files (length-prefixed); `prepare vocaset` must report problems or throw a
// codetalker::Error, write nothing outside its output folder, and never crash.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"

namespace fs = std::filesystem;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const fs::path root = fs::temp_directory_path() / ("codetalker-fuzz-voca-" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root / "raw");
  const char* names[4] = {"data_verts.npy", "subj_seq_to_idx.pkl", "raw_audio_fixed.pkl", "templates.pkl"};
  size_t p = 0;
  for (const char* n : names) {
    uint32_t len = 0;
    if (p + 4 <= size) {
      len = uint32_t(data[p]) | uint32_t(data[p + 1]) << 8 | uint32_t(data[p + 2]) << 16 | uint32_t(data[p + 3]) << 24;
      p += 4;
    }
    if (len > size - p) len = uint32_t(size - p);
    std::FILE* f = std::fopen((root / "raw" / n).c_str(), "wb");
    if (!f) return 0;
    if (len) std::fwrite(data + p, 1, len, f);
    std::fclose(f);
    p += len;
  }
  codetalker::data::PrepareOptions o;
  o.quiet = true;
  try {
    (void)codetalker::data::prepare_vocaset((root / "raw").string(), (root / "out").string(), o);
  } catch (const codetalker::Error&) {
  }
  for (const auto& e : fs::directory_iterator(root))
    if (e.path().filename() != "raw" && e.path().filename() != "out") __builtin_trap();  // escaped --out
  return 0;
}
