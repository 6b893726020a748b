#include "codetalker/train/stage2.h"

#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>

#include "codetalker/data/dataset.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/progress.h"
#include "codetalker/train/common.h"

namespace fs = std::filesystem;

namespace codetalker {

namespace {

struct StageIISample {
  torch::Tensor audio, tmpl, vertices;
};

StageIISample load_sample(const data::Dataset& ds, const data::Sample& s) {
  io::Audio a = io::load_speech_16k(s.wav_file);
  auto audio = torch::tensor(io::normalize_speech(a.samples)).unsqueeze(0);
  return {audio, to_tensor(ds.template_of(s.subject)).unsqueeze(0), to_tensor(ds.load_vertices(s)).unsqueeze(0)};
}

NamedArrays stage2_state(torch::nn::Module& m) {
  NamedArrays out;
  for (auto& kv : state_dict(m))
    if (kv.first.rfind("autoencoder.", 0) != 0) out.push_back(std::move(kv));  // as save_checkpoint(stage=2)
  return out;
}

// The loss of one sample for one condition; fills the values to log ("loss" first among them).
using Stage2Loss = std::function<torch::Tensor(const StageIISample&, int64_t condition, StepLog&)>;

// The released train_pred.py loop for either decoder: Adam on the trainable parameters,
// validation = the mean logged values over the val split (unseen subjects: every condition).
void run_stage2_training(const io::Config& cfg, const RunOptions& opts, const data::Dataset& ds,
                         torch::nn::Module& model, int64_t vertice_dim, const Stage2Loss& loss_of) {
  const auto& train = ds.samples(data::Split::Train);
  if (ds.vertex_dim() != vertice_dim)
    throw FormatError(cfg.source(), "vertice_dim is " + std::to_string(vertice_dim) +
                                        " but the dataset templates have " + std::to_string(ds.vertex_dim()));
  auto optimizer_owner = make_stage2_optimizer(cfg, model);
  torch::optim::Optimizer& optimizer = *optimizer_owner;

  TrainLoop loop(cfg, opts.quiet, opts.dist);
  LoadOptions frozen;
  frozen.ignore_prefixes = {"autoencoder."};  // the frozen stage I comes from vqvae_pretrained_path
  loop.resume_if_asked(model, optimizer, frozen);
  loop.run(
      model, optimizer, static_cast<int64_t>(train.size()),
      [&](int64_t i, StepLog& log) {
        const auto& s = train[static_cast<size_t>(i)];
        return loss_of(load_sample(ds, s), ds.train_index(s.subject), log);
      },
      [&](int64_t rank, int64_t world, ValidationSums& out) {
        torch::NoGradGuard ng;
        out.sums = {{"loss", 0.0}};
        out.items_name = "evaluations";
        int64_t item = 0;  // (sequence, condition) pairs, dealt out to the ranks in turn
        for (const auto& s : ds.samples(data::Split::Val)) {
          const auto conditions = ds.conditions_for(s.subject);  // seen subject: itself; unseen: every condition
          StageIISample x;
          for (int c : conditions) {
            if (item++ % world != rank) continue;
            if (!x.audio.defined()) x = load_sample(ds, s);
            StepLog l;
            loss_of(x, c, l);
            for (const auto& kv : l) out.sums[kv.first] += kv.second;
            ++out.items;
          }
        }
      },
      [&](const std::string& path) { write_state_dict_file(path, stage2_state(model)); });
}

// `test` for either decoder: <save_folder>/<stem>_condition_<subject>.npy for the test split.
int64_t run_stage2_test(const io::Config& cfg, const RunOptions& opts, const data::Dataset& ds,
                        const std::function<torch::Tensor(const StageIISample&, int64_t condition)>& predict) {
  const std::string out_dir = cfg.get_string("save_folder", "");
  torch::NoGradGuard ng;
  fs::create_directories(out_dir);
  fs::remove(fs::path(out_dir) / eval::kTestManifestFile);  // written again once every output is
  const auto& test = ds.samples(data::Split::Test);
  const auto subjects = cfg.get_string_list("train_subjects");
  eval::TestManifest manifest = test_manifest_for(ds, 2);
  int64_t written = 0, total = 0;
  for (const auto& s : test) total += static_cast<int64_t>(ds.conditions_for(s.subject).size());
  Progress progress("test", total, "predictions", opts.quiet);
  for (const auto& s : test) {
    auto x = load_sample(ds, s);
    manifest.sequences.push_back({s.stem, {}});
    for (int c : ds.conditions_for(s.subject)) {
      auto pred = predict(x, c);
      const std::string& condition = subjects[static_cast<size_t>(c)];
      io::write_npy((fs::path(out_dir) / (s.stem + "_condition_" + condition + ".npy")).string(), from_tensor(pred));
      manifest.sequences.back().conditions.push_back(condition);
      progress.update(++written);
    }
  }
  progress.finish();
  eval::write_test_manifest(out_dir, manifest);
  return written;
}

}  // namespace

std::unique_ptr<torch::optim::Optimizer> make_stage2_optimizer(const io::Config& cfg, torch::nn::Module& model) {
  std::vector<torch::Tensor> trainable;
  for (auto& p : model.parameters())
    if (p.requires_grad()) trainable.push_back(p);
  return std::make_unique<torch::optim::Adam>(trainable, torch::optim::AdamOptions(cfg.get_double("base_lr")));
}

void train_stage2(const io::Config& cfg, const RunOptions& opts) {
  const StageIIDecoder decoder = stage2_decoder(cfg);  // an unknown decoder fails before anything runs
  const CEWeights cw = decoder == StageIIDecoder::CE ? ce_weights_from(cfg) : CEWeights{};
  data::Dataset ds(dataset_spec_from(cfg));
  if (ds.samples(data::Split::Train).empty())
    throw FormatError(ds.spec().data_root, "no training sequences found for train_subjects");
  torch::manual_seed(static_cast<uint64_t>(cfg.get_int("manual_seed", 131)));
  StageIIPaths paths;
  const std::string weight = cfg.has("weight") && !cfg.is_null("weight") ? cfg.get_string("weight") : "";
  paths.stage2 = weight;
  if (decoder == StageIIDecoder::CE) {
    CodeTalkerCE model = load_codetalker_ce(cfg, paths);
    run_stage2_training(cfg, opts, ds, *model, model->config().vertice_dim,
                        [&](const StageIISample& x, int64_t c, StepLog& log) {
                          CELosses l;
                          auto loss = model->loss(x.audio, x.tmpl, x.vertices, c, cw, &l);
                          log = {{"loss", l.loss},           {"ce", l.ce},
                                 {"accuracy", l.accuracy},   {"loss_reg", l.loss_reg},
                                 {"loss_motion", l.loss_motion}};
                          return loss;
                        });
    return;
  }
  CodeTalker model = load_codetalker(cfg, paths);
  const double mw = cfg.get_double("motion_weight", 1.0), rw = cfg.get_double("reg_weight", 1.0);
  const double own = cfg.get_double("scheduled_sampling", 0.0);
  if (own < 0 || own > 1) throw FormatError(cfg.source(), "scheduled_sampling must be in [0, 1]");
  run_stage2_training(cfg, opts, ds, *model, model->config().vertice_dim,
                      [&](const StageIISample& x, int64_t c, StepLog& log) {
                        StageIILosses l;
                        // Validation (eval mode) measures the released teacher-forced loss.
                        const double p = model->is_training() ? own : 0.0;
                        auto loss = model->loss(x.audio, x.tmpl, x.vertices, c, mw, rw, &l, p);
                        log = {{"loss", l.loss}, {"loss_motion", l.loss_motion}, {"loss_reg", l.loss_reg}};
                        return loss;
                      });
}

int64_t test_stage2(const io::Config& cfg, const RunOptions& opts) {
  const StageIIDecoder decoder = stage2_decoder(cfg);
  const std::string model_path = cfg.get_string("model_path", "");
  const std::string out_dir = cfg.get_string("save_folder", "");
  if (model_path.empty()) throw FormatError(cfg.source(), "test needs model_path (pass: model_path FILE)");
  if (out_dir.empty()) throw FormatError(cfg.source(), "test needs save_folder (pass: save_folder DIR)");
  data::Dataset ds(dataset_spec_from(cfg));
  StageIIPaths paths;
  paths.stage2 = model_path;
  if (decoder == StageIIDecoder::CE) {  // greedy decoding
    CodeTalkerCE model = load_codetalker_ce(cfg, paths);
    model->eval();
    return run_stage2_test(cfg, opts, ds, [&](const StageIISample& x, int64_t c) {
      return model->predict(x.audio, x.tmpl, {c, std::nullopt, 1.0});
    });
  }
  CodeTalker model = load_codetalker(cfg, paths);
  model->eval();
  return run_stage2_test(cfg, opts, ds, [&](const StageIISample& x, int64_t c) {
    return model->predict(x.audio, x.tmpl, {c, std::nullopt, 1.0});
  });
}

}  // namespace codetalker
