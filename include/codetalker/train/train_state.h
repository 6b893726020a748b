// The resumable state of a training run as one consistent unit (issue 14).
//
// <save_path>/model/ holds
//   state/model-<step>.pth.tar   the weights (the released {'state_dict': …} layout)
//   state/optim-<step>.pth       optimizer moments/steps per parameter + the LibTorch RNG state
//                                (a plain torch.save dict: our safe reader reads it back)
//   train_state.json             the commit record: epoch, step, both file names, sizes, CRC-32s
//   model.pth.tar                the latest weights under the released name (a hard link)
// A save writes and fsyncs both state files, then replaces train_state.json atomically (the
// commit), then re-links model.pth.tar and removes older state files. Killed at any moment,
// train_state.json names a complete, matching pair; resume checks sizes and CRCs and reads
// everything with the project's safe checkpoint reader (no torch::load of a file a user may
// have been sent).
#pragma once

#include <torch/optim/optimizer.h>

#include <cstdint>
#include <functional>
#include <map>
#include <string>

namespace codetalker {

struct TrainPoint {
  int64_t epoch = 0;  // epochs completed
  int64_t step = 0;   // optimizer steps taken
  // A run stopped inside epoch `epoch` (max_steps): the positions of its order already taken
  // (sampler.h), and the sums of the values logged so far in it (for the epoch's mean).
  int64_t epoch_position = 0;
  std::map<std::string, double> epoch_sums;
  int64_t epoch_count = 0;
};

// Writes the unit described above; save_model(path) writes the weights to `path`.
void save_train_state(const std::string& model_dir, const torch::optim::Optimizer& opt, const TrainPoint& at,
                      const std::function<void(const std::string&)>& save_model);

struct ResumeState {
  TrainPoint at;
  std::string checkpoint;  // the weights that belong to the optimizer state
};

// Reads the commit record of `model_dir`, verifies both files, restores the optimizer state
// (parameters matched by order and shape; Adam, AdamW or SGD) and the RNG state. FormatError
// naming the file for anything missing, mismatched or malformed.
ResumeState load_train_state(const std::string& model_dir, torch::optim::Optimizer& opt);

}  // namespace codetalker
