// libFuzzer target: speech files through read_audio (libsndfile, then FFmpeg's libraries
// restricted to the file protocol and the listed demuxers) and the 16 kHz resampler.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Both decoders read files: one scratch file per process.
  static const std::string path = "/tmp/codetalker-fuzz-audio-" + std::to_string(::getpid()) + ".bin";
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  if (size) std::fwrite(data, 1, size, f);
  std::fclose(f);
  try {
    codetalker::io::Audio a = codetalker::io::read_audio(path);
    if (a.samples.size() < (1u << 16)) (void)codetalker::io::resample(a.samples, a.sample_rate, 16000);
  } catch (const codetalker::Error&) {
  }
  return 0;
}
