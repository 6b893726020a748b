#include "codetalker/train/common.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/progress.h"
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

namespace {
std::string opt_string(const io::Config& cfg, const std::string& key) {
  return cfg.has(key) && !cfg.is_null(key) ? cfg.get_string(key) : std::string();
}
}  // namespace

TrainLoop::TrainLoop(const io::Config& cfg, bool quiet) : cfg_(cfg), quiet_(quiet) {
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
  fs::create_directories(fs::path(save_path_) / "model");
}

std::string TrainLoop::checkpoint_path() const { return (fs::path(save_path_) / "model" / "model.pth.tar").string(); }

double TrainLoop::lr_for_epoch(int64_t epoch) const {
  // StepLR(step_size, gamma) stepped once per epoch, as the original.
  return step_lr_ ? base_lr_ * std::pow(gamma_, static_cast<double>(epoch / step_size_)) : base_lr_;
}

void TrainLoop::resume_if_asked(torch::nn::Module& model, torch::optim::Optimizer& opt, const LoadOptions& lo) {
  const std::string resume = opt_string(cfg_, "resume");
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
  if (!quiet_) std::fprintf(stderr, "resumed from %s at epoch %lld, step %lld\n", resume.c_str(),
                            static_cast<long long>(start_epoch_), static_cast<long long>(step_));
}

void TrainLoop::log(const std::string& kind, int64_t epoch, const StepLog& values) {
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
                         int64_t epochs_done) {
  save_train_state((fs::path(save_path_) / "model").string(), opt, {epochs_done, step_}, save);
}

void TrainLoop::run(torch::nn::Module& model, torch::optim::Optimizer& opt, int64_t n,
                    const std::function<void(int64_t, StepLog&)>& step, const std::function<void(StepLog&)>& validate,
                    const std::function<void(const std::string&)>& save) {
  const int64_t total = max_steps_ > 0 ? std::min(max_steps_, (epochs_ - start_epoch_) * n + step_)
                                       : (epochs_ - start_epoch_) * n + step_;
  Progress progress("train", total, "steps", quiet_);
  for (int64_t epoch = start_epoch_; epoch < epochs_; ++epoch) {
    const double lr = lr_for_epoch(epoch);
    for (auto& g : opt.param_groups()) g.options().set_lr(lr);
    std::vector<int64_t> order(static_cast<size_t>(n));
    std::iota(order.begin(), order.end(), 0);
    std::mt19937_64 rng(seed_ + static_cast<uint64_t>(epoch));
    std::shuffle(order.begin(), order.end(), rng);
    model.train();
    StepLog sum;
    int64_t count = 0;
    bool stop = false;
    for (int64_t i : order) {
      StepLog l;
      step(i, l);
      ++step_;
      ++count;
      for (const auto& kv : l) sum[kv.first] += kv.second;
      std::ostringstream detail;
      detail << "epoch " << epoch + 1 << "/" << epochs_;
      for (const auto& kv : l) detail << "  " << kv.first << " " << kv.second;
      detail << "  lr " << lr;
      progress.update(step_, detail.str());
      if (step_ % print_freq_ == 0) {
        StepLog withlr = l;
        withlr["lr"] = lr;
        log("step", epoch + 1, withlr);
      }
      if (max_steps_ > 0 && step_ >= max_steps_) {
        stop = true;
        break;
      }
    }
    StepLog mean;
    for (const auto& kv : sum) mean[kv.first] = kv.second / std::max<int64_t>(1, count);
    mean["lr"] = lr;
    log("epoch", epoch + 1, mean);
    const int64_t epoch_log = epoch + 1;
    if (stop) {
      save_all(opt, save, epoch_log);  // a resumed run continues with the next epoch
      break;
    }
    // Saved before validation: a crash there loses nothing.
    if (epoch_log % save_freq_ == 0 || epoch_log == epochs_) save_all(opt, save, epoch_log);
    if (evaluate_ && epoch_log % eval_freq_ == 0) {
      model.eval();
      StepLog v;
      validate(v);
      log("val", epoch_log, v);
      if (!quiet_) {
        std::fprintf(stderr, "\nval epoch %lld:", static_cast<long long>(epoch_log));
        for (const auto& kv : v) std::fprintf(stderr, " %s %.6g", kv.first.c_str(), kv.second);
        std::fputc('\n', stderr);
      }
    }
  }
  progress.finish();
}

}  // namespace codetalker
