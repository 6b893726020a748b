// What stage I and stage II training share: the epoch loop with the released
// schedule (StepLR, eval_freq, save_freq), checkpoints, resume, logs and progress.
#pragma once

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include <functional>
#include <map>
#include <string>

#include "codetalker/data/dataset.h"
#include "codetalker/io/config.h"
#include "codetalker/models/state_dict.h"

namespace codetalker {

// DATA keys → dataset spec (data_root resolved relative to the working directory, as the original).
data::DatasetSpec dataset_spec_from(const io::Config& cfg);

using StepLog = std::map<std::string, double>;

class TrainLoop {
 public:
  TrainLoop(const io::Config& cfg, bool quiet);

  // With `resume FILE`: loads the training state recorded beside FILE (train_state.h: the
  // weights it belongs to, the optimizer and RNG state, the epoch/step counters).
  // `opts` says which model keys the checkpoint may lack (stage II saves no autoencoder.*).
  void resume_if_asked(torch::nn::Module& model, torch::optim::Optimizer& opt, const LoadOptions& opts = {});

  // Runs epochs [start, epochs): each visits the n samples in a seeded shuffled
  // order calling step(i); lr follows StepLR; validation every eval_freq
  // epochs; save(path) every save_freq epochs and when max_steps stops the run.
  void run(torch::nn::Module& model, torch::optim::Optimizer& opt, int64_t n,
           const std::function<void(int64_t, StepLog&)>& step, const std::function<void(StepLog&)>& validate,
           const std::function<void(const std::string&)>& save);

  int64_t global_step() const { return step_; }
  std::string checkpoint_path() const;  // <save_path>/model/model.pth.tar

 private:
  void log(const std::string& kind, int64_t epoch, const StepLog& values);
  void save_all(torch::optim::Optimizer& opt, const std::function<void(const std::string&)>& save,
                int64_t epochs_done);
  double lr_for_epoch(int64_t epoch) const;

  const io::Config& cfg_;
  bool quiet_;
  std::string save_path_;
  int64_t epochs_, start_epoch_ = 0, step_ = 0, max_steps_;
  int64_t eval_freq_, save_freq_, print_freq_;
  bool step_lr_, evaluate_;
  int64_t step_size_;
  double gamma_, base_lr_;
  uint64_t seed_;
};

}  // namespace codetalker
