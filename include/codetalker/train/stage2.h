// Stage II set-up from released-style configs, training and test-set prediction
// (the released main/train_pred.py and test_pred.py recipe, SPEC §4).
#pragma once

#include <string>

#include "codetalker/io/config.h"
#include "codetalker/models/load.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/codetalker_ce.h"
#include "codetalker/train/stage1.h"

namespace codetalker {

// `codetalker train` for stage II (either decoder; the log has CE and accuracy for ce).
void train_stage2(const io::Config& cfg, const RunOptions& opts);

// `codetalker test` for stage II: <save_folder>/npy/<stem>_condition_<subject>.npy.
int64_t test_stage2(const io::Config& cfg, const RunOptions& opts);

}  // namespace codetalker
