// Models from released-style configs and checkpoints: config keys → model configs, and
// loaders with strict key and shape checks. Used by inference, training, the C API and the
// Python module (no training code needed to load a model).
#pragma once

#include <string>

#include "codetalker/io/config.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/codetalker_ce.h"
#include "codetalker/models/vq_autoencoder.h"

namespace codetalker {

// NETWORK/VQuantizer keys → model config; `dropout` (registered extra key) overrides p.
VQConfig vq_config_from(const io::Config& cfg);
// Registers the keys codetalker adds to the released layout (max_steps, dropout, ...).
void register_extra_keys(io::Config& cfg);

// Builds the model and loads an official-format checkpoint with strict key and shape checks.
VQAutoEncoder load_vq_autoencoder(const VQConfig& c, const std::string& checkpoint);

// NETWORK/PREDICTOR/VQuantizer keys (+ the wav2vec2 folder's config.json, or the
// built-in base-960h when it has none) → model config.
CodeTalkerConfig codetalker_config_from(const io::Config& cfg, const std::string& wav2vec2_dir);

struct StageIIPaths {
  std::string stage2;    // trained stage-II checkpoint ("" = start training from the HF wav2vec2 weights)
  std::string vqvae;     // stage-I checkpoint ("" = vqvae_pretrained_path)
  std::string wav2vec2;  // Hugging Face folder ("" = wav2vec2model_path)
};

// The stage-II decoder a config selects (PREDICTOR.decoder, a registered extra key):
// regression = CodeTalker (the default), ce = the cross-entropy variant of Table 3
// (codetalker_ce.h). Any other value → FormatError naming the config and the valid values.
enum class StageIIDecoder { Regression, CE };
StageIIDecoder stage2_decoder(const io::Config& cfg);
const char* decoder_name(StageIIDecoder d);
// LOSS.ce_weight / reg_weight / motion_weight for the ce decoder (defaults 1, 1, 1 as the
// config keys; Table 3 sets reg/motion to 0 for its first variants). All 0 → FormatError.
CEWeights ce_weights_from(const io::Config& cfg);

// Builds CodeTalker and loads every key strictly: the stage-I model into
// `autoencoder.*`, the stage-II checkpoint for the rest (or the wav2vec2 folder's
// weights when no stage-II checkpoint is given). A config selecting `decoder ce` → Error
// (use load_codetalker_ce).
CodeTalker load_codetalker(const io::Config& cfg, const StageIIPaths& paths);
// The same for `decoder ce`; a checkpoint of the other decoder → FormatError naming the
// first missing/unexpected key and the decoder the config selects.
CodeTalkerCE load_codetalker_ce(const io::Config& cfg, const StageIIPaths& paths);

// Index of `subject` in train_subjects; unknown → an error listing the valid ones.
int64_t condition_index(const io::Config& cfg, const std::string& subject);

}  // namespace codetalker
