// What stage I and stage II training share: the epoch loop with the released
// schedule (StepLR, eval_freq, save_freq), checkpoints, resume, logs and progress.
#pragma once

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include <functional>
#include <map>
#include <memory>
#include <string>

#include "codetalker/data/dataset.h"
#include "codetalker/eval/manifest.h"
#include "codetalker/io/config.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/train_state.h"

namespace codetalker {

// DATA keys → dataset spec (data_root resolved relative to the working directory, as the original).
data::DatasetSpec dataset_spec_from(const io::Config& cfg);

// The record `test` leaves beside its outputs for `eval` (eval/manifest.h): the dataset, its
// ground-truth stride, folder and templates (absolute); the caller adds the sequences.
eval::TestManifest test_manifest_for(const data::Dataset& ds, int stage);

using StepLog = std::map<std::string, double>;

class Distributed;

// Sums of the values a validation logs over the items it evaluated; the loop reduces them
// over the ranks and logs their means and `items` under the name items_name.
struct ValidationSums {
  StepLog sums;
  int64_t items = 0;
  std::string items_name = "items";
};

class TrainLoop {
 public:
  // `dist`: this process's rank of a data-parallel run (null: a single process). Only
  // rank 0 logs, shows progress and writes checkpoints.
  TrainLoop(const io::Config& cfg, bool quiet, std::shared_ptr<Distributed> dist = nullptr);

  // With `resume FILE`: loads the training state recorded beside FILE (train_state.h: the
  // weights it belongs to, the optimizer and RNG state, the epoch/step counters).
  // `resume auto`: <save_path>/model's state when there is one, else a fresh start (what a
  // job restarted with the same arguments wants, e.g. by torchrun --max-restarts).
  // `opts` says which model keys the checkpoint may lack (stage II saves no autoencoder.*).
  void resume_if_asked(torch::nn::Module& model, torch::optim::Optimizer& opt, const LoadOptions& opts = {});

  // Runs epochs [start, epochs): each visits the n samples in the seeded shuffled order of
  // sampler.h, grad_accum micro-batches per optimizer step on each rank; loss_of(i, log)
  // returns sample i's loss (and fills the values to log), the loop back-propagates it
  // scaled by 1/(samples in the step), sums the gradients over the ranks and steps the
  // optimizer. The random generator is seeded per sample (sample_seed). lr follows StepLR;
  // validate(rank, world, sums) every eval_freq epochs evaluates the items i with
  // i % world == rank; save(path) every save_freq epochs and when max_steps (optimizer
  // steps) stops the run.
  void run(torch::nn::Module& model, torch::optim::Optimizer& opt, int64_t n,
           const std::function<torch::Tensor(int64_t, StepLog&)>& loss_of,
           const std::function<void(int64_t, int64_t, ValidationSums&)>& validate,
           const std::function<void(const std::string&)>& save);

  int64_t global_step() const { return step_; }
  std::string checkpoint_path() const;  // <save_path>/model/model.pth.tar

 private:
  void log(const std::string& kind, int64_t epoch, const StepLog& values);
  // Means of `sums` over `count` items, both summed over the ranks first.
  StepLog reduced_means(StepLog sums, int64_t* count);
  // The training state at `at` (its step is this loop's).
  void save_all(torch::optim::Optimizer& opt, const std::function<void(const std::string&)>& save,
                const TrainPoint& at);
  double lr_for_epoch(int64_t epoch) const;

  const io::Config& cfg_;
  bool quiet_;
  std::shared_ptr<Distributed> dist_;
  int64_t grad_accum_;
  std::string save_path_;
  int64_t epochs_, start_epoch_ = 0, step_ = 0, max_steps_;
  // Resumed inside start_epoch_ (train_state.h): where its order continues, its sums so far.
  int64_t start_position_ = 0, start_count_ = 0;
  StepLog start_sums_;
  int64_t eval_freq_, save_freq_, print_freq_;
  bool step_lr_, evaluate_;
  int64_t step_size_;
  double gamma_, base_lr_;
  uint64_t seed_;
};

}  // namespace codetalker
