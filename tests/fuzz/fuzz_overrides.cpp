// libFuzzer target: `KEY VALUE` command-line overrides (merge_cfg_from_list coercion)
// applied to a released config: accepted or a codetalker::Error, never a crash.
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/config.h"
#include "codetalker/io/error.h"

using namespace codetalker::io;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const Config base = Config::from_string(
      "DATA:\n  dataset: vocaset\n  train_subjects: A B\n  read_audio: True\nLOSS:\n  reg_weight: 1.0\n"
      "NETWORK:\n  in_dim: 15069\n  quant_factor: 0\n  face_quan_num: 16\nTRAIN:\n  base_lr: 0.0001\n"
      "  epochs: 200\n  train_gpu: [0]\n  resume:\n  save_path: runs\n",
      "base.yaml");
  // Tokens separated by NUL bytes, as argv would hold them.
  std::vector<std::string> tokens(1);
  for (size_t i = 0; i < size && tokens.size() < 64; ++i) {
    if (data[i] == 0) tokens.emplace_back();
    else tokens.back() += static_cast<char>(data[i]);
  }
  Config c = base;
  try {
    c.merge_overrides(tokens);
    (void)c.to_yaml();
  } catch (const codetalker::Error&) {
  }
  return 0;
}
