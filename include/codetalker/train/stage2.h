// Stage II set-up from released-style configs, training and test-set prediction
// (the released main/train_pred.py and test_pred.py recipe).
#pragma once

#include <memory>
#include <string>

#include "codetalker/io/config.h"
#include "codetalker/models/load.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/codetalker_ce.h"
#include "codetalker/train/stage1.h"

namespace codetalker {

// Stage II's optimiser, as the released train_pred.py: Adam(base_lr) on the parameters that
// train (requires_grad: the frozen stage I and the wav2vec2 feature extractor are not).
std::unique_ptr<torch::optim::Optimizer> make_stage2_optimizer(const io::Config& cfg, torch::nn::Module& model);

// `codetalker train` for stage II (either decoder; the log has CE and accuracy for ce).
void train_stage2(const io::Config& cfg, const RunOptions& opts);

// `codetalker test` for stage II: <save_folder>/npy/<stem>_condition_<subject>.npy.
int64_t test_stage2(const io::Config& cfg, const RunOptions& opts);

}  // namespace codetalker
