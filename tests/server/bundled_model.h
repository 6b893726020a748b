// The bundled model's files, for the server tests.
#pragma once

#include <string>

#include "codetalker/codetalker.h"
#include "test_support.h"

namespace codetalker::test {

inline std::string bundled(const std::string& rel) { return source_dir() + "/" + rel; }

inline AnimatorOptions bundled_options() {
  AnimatorOptions o;
  o.config = bundled("config/synth/stage2.yaml");
  o.checkpoint = bundled("models/synth_stage2.pth.tar");
  o.vqvae = bundled("models/synth_stage1.pth.tar");
  o.wav2vec2 = bundled("config/synth/wav2vec2");
  return o;
}

}  // namespace codetalker::test
