// Stage II set-up from released-style configs, training and test-set prediction
// (the released main/train_pred.py and test_pred.py recipe, SPEC §4).
#pragma once

#include <string>

#include "codetalker/io/config.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/codetalker_ce.h"
#include "codetalker/train/stage1.h"

namespace codetalker {

// A path from a config: as given when it exists from the working directory (the
// original's rule), else relative to the folder holding config/<dataset>/.
std::string resolve_config_path(const io::Config& cfg, const std::string& path);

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

// `codetalker train` for stage II (either decoder; the log has CE and accuracy for ce).
void train_stage2(const io::Config& cfg, const RunOptions& opts);

// `codetalker test` for stage II: <save_folder>/npy/<stem>_condition_<subject>.npy.
int64_t test_stage2(const io::Config& cfg, const RunOptions& opts);

}  // namespace codetalker
