#include "codetalker/train/common.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/progress.h"
#include "codetalker/train/distributed.h"
#include "codetalker/train/sampler.h"
#include "codetalker/train/train_state.h"

namespace fs = std::filesystem;

namespace codetalker {

data::DatasetSpec dataset_spec_from(const io::Config& cfg) {
  data::DatasetSpec s;
  s.dataset = cfg.get_string("dataset");
  s.data_root = cfg.get_string("data_root");
  s.wav_path = cfg.get_string("wav_path", "wav");
  s.vertices_path = cfg.get_string("vertices_path", "vertices_npy");
  s.template_file = cfg.get_string("template_file", "templates.pkl");
  s.read_audio = cfg.get_bool("read_audio", false);
  s.train_subjects = cfg.get_string_list("train_subjects");
  s.val_subjects = cfg.get_string_list("val_subjects");
  s.test_subjects = cfg.get_string_list("test_subjects");
  return s;
}

eval::TestManifest test_manifest_for(const data::Dataset& ds, int stage) {
  const data::DatasetSpec& s = ds.spec();
  eval::TestManifest m;
  m.stage = stage;
  m.dataset = s.is_vocaset() ? eval::Dataset::Vocaset : eval::Dataset::BIWI;
  m.gt_stride = s.is_vocaset() ? 2 : 1;  // what Dataset::load_vertices keeps
  m.gt_dir = fs::absolute(fs::path(s.data_root) / s.vertices_path).lexically_normal().string();
  m.templates = fs::absolute(fs::path(s.data_root) / s.template_file).lexically_normal().string();
  return m;
}

namespace {
// The training point after `epochs` whole epochs.
TrainPoint completed(int64_t epochs) {
  TrainPoint p;
  p.epoch = epochs;
  return p;
}

std::string opt_string(const io::Config& cfg, const std::string& key) {
  return cfg.has(key) && !cfg.is_null(key) ? cfg.get_string(key) : std::string();
}
}  // namespace

TrainLoop::TrainLoop(const io::Config& cfg, bool quiet, std::shared_ptr<Distributed> dist)
    : cfg_(cfg), quiet_(quiet || (dist && dist->rank() != 0)), dist_(std::move(dist)) {
  save_path_ = opt_string(cfg, "save_path");
  if (save_path_.empty()) throw FormatError(cfg.source(), "training needs save_path (pass: save_path DIR)");
  epochs_ = cfg.get_int("epochs");
  start_epoch_ = cfg.get_int("start_epoch", 0);
  max_steps_ = cfg.get_int("max_steps", 0);
  eval_freq_ = std::max<int64_t>(1, cfg.get_int("eval_freq", 10));
  save_freq_ = std::max<int64_t>(1, cfg.get_int("save_freq", 1));
  print_freq_ = std::max<int64_t>(1, cfg.get_int("print_freq", 10));
  step_lr_ = cfg.get_bool("StepLR", false);
  evaluate_ = cfg.get_bool("evaluate", true);
  step_size_ = std::max<int64_t>(1, cfg.get_int("step_size", 1));
  gamma_ = cfg.get_double("gamma", 1.0);
  base_lr_ = cfg.get_double("base_lr");
  seed_ = static_cast<uint64_t>(cfg.get_int("manual_seed", 131));
  grad_accum_ = cfg.get_int("grad_accum", 1);
  if (grad_accum_ < 1) throw FormatError(cfg.source(), "grad_accum must be at least 1, got " + std::to_string(grad_accum_));
  if (!dist_ || dist_->rank() == 0) fs::create_directories(fs::path(save_path_) / "model");
}

std::string TrainLoop::checkpoint_path() const { return (fs::path(save_path_) / "model" / "model.pth.tar").string(); }

double TrainLoop::lr_for_epoch(int64_t epoch) const {
  // StepLR(step_size, gamma) stepped once per epoch, as the original.
  return step_lr_ ? base_lr_ * std::pow(gamma_, static_cast<double>(epoch / step_size_)) : base_lr_;
}

void TrainLoop::resume_if_asked(torch::nn::Module& model, torch::optim::Optimizer& opt, const LoadOptions& lo) {
  std::string resume = opt_string(cfg_, "resume");
  if (resume == "auto") {  // the latest state of this save_path when there is one (restarts by torchrun)
    resume = checkpoint_path();
    if (!fs::exists(fs::path(resume).parent_path() / "train_state.json")) return;
  }
  if (resume.empty()) return;
  // The weights that belong to the optimizer state (train_state.json's record), not
  // necessarily `resume` itself: after a crash model.pth.tar may lag one save behind.
  const ResumeState rs = load_train_state(fs::path(resume).parent_path().string(), opt);
  std::error_code ec;
  if (!fs::equivalent(resume, rs.checkpoint, ec) && fs::path(resume).filename() != "model.pth.tar" && !quiet_)
    std::fprintf(stderr, "note: resuming with %s, the weights the training state belongs to\n", rs.checkpoint.c_str());
  load_state_dict(model, read_state_dict_file(rs.checkpoint), rs.checkpoint, lo);
  start_epoch_ = rs.at.epoch;
  step_ = rs.at.step;
  start_position_ = rs.at.epoch_position;
  start_sums_ = rs.at.epoch_sums;
  start_count_ = rs.at.epoch_count;
  if (!quiet_) std::fprintf(stderr, "resumed from %s at epoch %lld, step %lld\n", resume.c_str(),
                            static_cast<long long>(start_epoch_), static_cast<long long>(step_));
}

void TrainLoop::log(const std::string& kind, int64_t epoch, const StepLog& values) {
  if (dist_ && dist_->rank() != 0) return;
  nlohmann::json j;
  j["kind"] = kind;
  j["epoch"] = epoch;
  j["step"] = step_;
  for (const auto& kv : values) j[kv.first] = kv.second;
  j["time"] = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  std::ofstream f(fs::path(save_path_) / "train_log.jsonl", std::ios::app);
  f << j.dump() << "\n";
}

void TrainLoop::save_all(torch::optim::Optimizer& opt, const std::function<void(const std::string&)>& save,
                         const TrainPoint& at) {
  if (dist_ && dist_->rank() != 0) return;
  TrainPoint p = at;
  p.step = step_;
  save_train_state((fs::path(save_path_) / "model").string(), opt, p, save);
}

StepLog TrainLoop::reduced_means(StepLog sums, int64_t* count) {
  if (dist_) {
    const std::string key = "\x01count";  // sorts first, clashes with no logged name
    sums[key] = static_cast<double>(*count);
    dist_->allreduce_sums(sums);
    *count = static_cast<int64_t>(sums[key]);
    sums.erase(key);
  }
  for (auto& kv : sums) kv.second /= static_cast<double>(std::max<int64_t>(1, *count));
  return sums;
}

void TrainLoop::run(torch::nn::Module& model, torch::optim::Optimizer& opt, int64_t n,
                    const std::function<torch::Tensor(int64_t, StepLog&)>& loss_of,
                    const std::function<void(int64_t, int64_t, ValidationSums&)>& validate,
                    const std::function<void(const std::string&)>& save) {
  const int64_t world = dist_ ? dist_->world() : 1, rank = dist_ ? dist_->rank() : 0;
  std::vector<torch::Tensor> params;
  for (const auto& g : opt.param_groups())
    for (const auto& p : g.params()) params.push_back(p);
  if (dist_) dist_->broadcast_module(model);  // every rank starts from rank 0's weights
  if (start_position_ > n)
    throw FormatError(fs::path(save_path_).string(), "the training state to resume is at position " +
                                                         std::to_string(start_position_) + " of an epoch, but the "
                                                         "training split has " + std::to_string(n) + " samples");
  const int64_t per_epoch = EpochSampler(n, seed_, 0, world, rank, grad_accum_).steps();
  const int64_t left_in_first = EpochSampler(n, seed_, start_epoch_, world, rank, grad_accum_, start_position_).steps();
  const int64_t planned = std::max<int64_t>(0, (epochs_ - start_epoch_ - 1) * per_epoch + left_in_first) + step_;
  const int64_t total = max_steps_ > 0 ? std::min(max_steps_, planned) : planned;
  Progress progress("train", total, "steps", quiet_);
  for (int64_t epoch = start_epoch_; epoch < epochs_; ++epoch) {
    const double lr = lr_for_epoch(epoch);
    for (auto& g : opt.param_groups()) g.options().set_lr(lr);
    // A run resumed inside this epoch continues its order where the stop left it.
    const bool resumed_inside = epoch == start_epoch_ && start_position_ > 0;
    const EpochSampler sampler(n, seed_, epoch, world, rank, grad_accum_, resumed_inside ? start_position_ : 0);
    model.train();
    StepLog sum = resumed_inside && rank == 0 ? start_sums_ : StepLog{};
    int64_t count = resumed_inside && rank == 0 ? start_count_ : 0;
    bool stop = false;
    int64_t position = resumed_inside ? start_position_ : 0;  // of the epoch order, taken so far
    for (int64_t j = 0; j < sampler.steps(); ++j) {
      opt.zero_grad();
      const double scale = 1.0 / static_cast<double>(sampler.step_samples(j));
      StepLog step_sum;
      int64_t step_count = 0;
      for (const MicroBatch& mb : sampler.micro_batches(j)) {
        torch::manual_seed(sample_seed(seed_, epoch, mb.position));
        StepLog l;
        torch::Tensor loss = loss_of(mb.sample, l);
        (loss * scale).backward();
        for (const auto& kv : l) step_sum[kv.first] += kv.second;
        ++step_count;
      }
      if (dist_) dist_->allreduce_gradients(params);
      opt.step();
      ++step_;
      position = sampler.end_of(j);
      for (const auto& kv : step_sum) sum[kv.first] += kv.second;
      count += step_count;
      if (!quiet_) {
        std::ostringstream detail;
        detail << "epoch " << epoch + 1 << "/" << epochs_;
        for (const auto& kv : step_sum) detail << "  " << kv.first << " " << kv.second / std::max<int64_t>(1, step_count);
        detail << "  lr " << lr;
        progress.update(step_, detail.str());
      }
      if (step_ % print_freq_ == 0) {
        StepLog withlr = reduced_means(step_sum, &step_count);
        withlr["lr"] = lr;
        log("step", epoch + 1, withlr);
      }
      if (max_steps_ > 0 && step_ >= max_steps_) {
        stop = true;
        break;
      }
    }
    const int64_t epoch_log = epoch + 1;
    if (stop && position < n) {
      // Stopped inside the epoch: the state says where its order continues and carries the
      // sums of the values logged so far over all ranks (rank 0 resumes with them, the others
      // from zero); the epoch is logged when a resumed run completes it.
      TrainPoint at;
      at.epoch = epoch;
      at.epoch_position = position;
      at.epoch_count = count;
      at.epoch_sums = reduced_means(sum, &at.epoch_count);
      for (auto& kv : at.epoch_sums) kv.second *= static_cast<double>(at.epoch_count);
      save_all(opt, save, at);
      break;
    }
    StepLog mean = reduced_means(sum, &count);
    mean["lr"] = lr;
    if (dist_) mean["grad_sync_s"] = dist_->gradient_sync_seconds();  // rank 0's, since the start
    log("epoch", epoch_log, mean);
    if (stop) {
      save_all(opt, save, completed(epoch_log));  // a resumed run continues with the next epoch
      break;
    }
    // Saved before validation: a crash there loses nothing.
    if (epoch_log % save_freq_ == 0 || epoch_log == epochs_) save_all(opt, save, completed(epoch_log));
    if (evaluate_ && epoch_log % eval_freq_ == 0) {
      model.eval();
      ValidationSums vs;
      validate(rank, world, vs);
      int64_t items = vs.items;
      StepLog v = reduced_means(vs.sums, &items);
      v[vs.items_name] = static_cast<double>(items);
      log("val", epoch_log, v);
      if (!quiet_) {
        std::fprintf(stderr, "\nval epoch %lld:", static_cast<long long>(epoch_log));
        for (const auto& kv : v) std::fprintf(stderr, " %s %.6g", kv.first.c_str(), kv.second);
        std::fputc('\n', stderr);
      }
    }
  }
  progress.finish();
  if (dist_) dist_->barrier();  // every rank ends together (a late failure is not a success)
}

}  // namespace codetalker
