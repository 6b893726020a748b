// What a dataset's name implies, in one place: frame rate, how speech maps onto frames,
// the streaming/encoding granularity and the mesh size.
#pragma once

#include <cctype>
#include <cstdint>
#include <string>

#include "codetalker/io/error.h"

namespace codetalker::data {

struct DatasetTraits {
  const char* name;              // the configs' `dataset` value: "vocaset" or "BIWI"
  double fps;                    // animation frames per second
  int64_t audio_rows_per_frame;  // decoder-memory rows per frame: VOCASET's 50 Hz features are
                                 // interpolated to 30 fps (1); BIWI keeps 50 Hz for 25 fps (2)
  int64_t unit_samples;          // audio unit of blocked/streamed encoding: 0.1 s | 0.04 s at 16 kHz
  int64_t unit_frames;           // frames per unit: 3 | 1
  int64_t vertices;              // the dataset's mesh: FLAME 5023 | BIWI 23370
};

inline const DatasetTraits& vocaset_traits() {
  static const DatasetTraits t{"vocaset", 30.0, 1, 1600, 3, 5023};
  return t;
}
inline const DatasetTraits& biwi_traits() {
  static const DatasetTraits t{"BIWI", 25.0, 2, 640, 1, 23370};
  return t;
}

// "vocaset" / "BIWI" in any case; anything else → Error naming both.
inline const DatasetTraits& dataset_traits(const std::string& name) {
  std::string n;
  for (char ch : name) n += static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (n == "vocaset") return vocaset_traits();
  if (n == "biwi") return biwi_traits();
  throw Error("unknown dataset '" + name + "' (vocaset or BIWI)");
}

// The dataset whose mesh has this many vertices, or nullptr.
inline const DatasetTraits* dataset_traits_for_vertices(int64_t vertices) {
  if (vertices == vocaset_traits().vertices) return &vocaset_traits();
  if (vertices == biwi_traits().vertices) return &biwi_traits();
  return nullptr;
}

}  // namespace codetalker::data
