#include "codetalker/train/stage2.h"

#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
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

std::string resolve_config_path(const io::Config& cfg, const std::string& path) {
  if (path.empty() || fs::path(path).is_absolute() || fs::exists(path)) return path;
  // config/<dataset>/<file>.yaml → the folder that holds config/.
  const fs::path root = fs::path(cfg.source()).parent_path().parent_path().parent_path();
  const fs::path alt = root / path;
  return fs::exists(alt) ? alt.string() : path;
}

CodeTalkerConfig codetalker_config_from(const io::Config& cfg, const std::string& wav2vec2_dir) {
  CodeTalkerConfig c;
  c.vq = vq_config_from(cfg);
  c.dataset = cfg.get_string("dataset") == "BIWI" ? Variant::BIWI : Variant::Vocaset;
  c.vq.variant = c.dataset;
  c.feature_dim = cfg.get_int("feature_dim");
  c.vertice_dim = cfg.get_int("vertice_dim");
  c.period = cfg.get_int("period");
  c.num_layers = cfg.get_int("num_layers");
  c.n_head = cfg.get_int("n_head", 4);
  c.n_subjects = static_cast<int64_t>(cfg.get_string_list("train_subjects").size());
  if (c.n_subjects == 0) throw FormatError(cfg.source(), "train_subjects is empty");
  const std::string json = wav2vec2_dir.empty() ? std::string() : wav2vec2_dir + "/config.json";
  if (!json.empty() && fs::exists(json)) c.wav2vec2 = Wav2Vec2Config::from_json_file(json);
  if (cfg.has("dropout") && !cfg.is_null("dropout")) {
    const double p = cfg.get_double("dropout");
    c.dropout = p;
    c.vq.dropout = p;
    c.wav2vec2.set_all_dropout(p);
  }
  return c;
}

int64_t condition_index(const io::Config& cfg, const std::string& subject) {
  const auto subjects = cfg.get_string_list("train_subjects");
  for (size_t i = 0; i < subjects.size(); ++i)
    if (subjects[i] == subject) return static_cast<int64_t>(i);
  std::string list;
  for (const auto& s : subjects) list += (list.empty() ? "" : ", ") + s;
  throw Error("unknown condition subject '" + subject + "': the model was trained on " + list);
}

CodeTalker load_codetalker(const io::Config& cfg, const StageIIPaths& paths) {
  const std::string w2v = resolve_config_path(
      cfg, !paths.wav2vec2.empty() ? paths.wav2vec2 : cfg.get_string("wav2vec2model_path", ""));
  const std::string vq = resolve_config_path(
      cfg, !paths.vqvae.empty() ? paths.vqvae : cfg.get_string("vqvae_pretrained_path", ""));
  if (vq.empty() || !fs::exists(vq))
    throw FormatError(cfg.source(), "stage-I checkpoint not found: '" + vq + "' (vqvae_pretrained_path or --vqvae)");
  CodeTalker m(codetalker_config_from(cfg, fs::is_directory(w2v) ? w2v : std::string()));
  load_state_dict(*m->autoencoder, read_state_dict_file(vq), vq);
  if (!paths.stage2.empty()) {
    // The released save omits autoencoder.*: every other key must be there.
    NamedArrays arrays;
    NamedArrays audio;
    for (auto& kv : read_state_dict_file(paths.stage2)) {
      if (kv.first.rfind("autoencoder.", 0) == 0) continue;
      if (kv.first.rfind("audio_encoder.", 0) == 0) audio.emplace_back(kv.first.substr(14), kv.second);
      else arrays.emplace_back(kv.first, kv.second);
    }
    for (auto& kv : canonical_wav2vec2_keys(audio)) arrays.emplace_back("audio_encoder." + kv.first, kv.second);
    LoadOptions opts;
    opts.ignore_prefixes = {"autoencoder."};
    load_state_dict(*m, arrays, paths.stage2, opts);
  } else {
    if (!fs::is_directory(w2v))
      throw FormatError(cfg.source(), "wav2vec2 folder not found: '" + w2v + "' (wav2vec2model_path or --wav2vec2)");
    if (fs::exists(fs::path(w2v) / "model.safetensors") || fs::exists(fs::path(w2v) / "pytorch_model.bin"))
      load_wav2vec2_weights(m->audio_encoder, read_hf_weights(w2v), w2v);
    else  // an architecture-only folder (e.g. config/synth/wav2vec2): train the speech encoder from scratch
      std::fprintf(stderr, "note: %s has no weights: the wav2vec2 encoder starts from random initialisation\n",
                   w2v.c_str());
  }
  return m;
}

namespace {

struct StageIISample {
  torch::Tensor audio, tmpl, vertices;
};

StageIISample load_sample(const data::Dataset& ds, const data::Sample& s) {
  io::Audio a = io::load_speech_16k(s.wav_file);
  auto audio = torch::tensor(io::normalize_speech(a.samples)).unsqueeze(0);
  return {audio, to_tensor(ds.template_of(s.subject)).unsqueeze(0), to_tensor(ds.load_vertices(s)).unsqueeze(0)};
}

NamedArrays stage2_state(CodeTalker& m) {
  NamedArrays out;
  for (auto& kv : state_dict(*m))
    if (kv.first.rfind("autoencoder.", 0) != 0) out.push_back(std::move(kv));  // as save_checkpoint(stage=2)
  return out;
}

}  // namespace

void train_stage2(const io::Config& cfg, const RunOptions& opts) {
  data::Dataset ds(dataset_spec_from(cfg));
  const auto& train = ds.samples(data::Split::Train);
  if (train.empty()) throw FormatError(ds.spec().data_root, "no training sequences found for train_subjects");
  torch::manual_seed(static_cast<uint64_t>(cfg.get_int("manual_seed", 131)));
  StageIIPaths paths;
  const std::string weight = cfg.has("weight") && !cfg.is_null("weight") ? cfg.get_string("weight") : "";
  paths.stage2 = weight;
  CodeTalker model = load_codetalker(cfg, paths);
  if (ds.vertex_dim() != model->config().vertice_dim)
    throw FormatError(cfg.source(), "vertice_dim is " + std::to_string(model->config().vertice_dim) +
                                        " but the dataset templates have " + std::to_string(ds.vertex_dim()));
  std::vector<torch::Tensor> trainable;
  for (auto& p : model->parameters())
    if (p.requires_grad()) trainable.push_back(p);
  torch::optim::Adam optimizer(trainable, torch::optim::AdamOptions(cfg.get_double("base_lr")));
  const double mw = cfg.get_double("motion_weight", 1.0), rw = cfg.get_double("reg_weight", 1.0);

  TrainLoop loop(cfg, opts.quiet);
  LoadOptions frozen;
  frozen.ignore_prefixes = {"autoencoder."};  // the frozen stage I comes from vqvae_pretrained_path
  loop.resume_if_asked(*model, optimizer, frozen);
  loop.run(
      *model, optimizer, static_cast<int64_t>(train.size()),
      [&](int64_t i, StepLog& log) {
        const auto& s = train[static_cast<size_t>(i)];
        auto x = load_sample(ds, s);
        StageIILosses l;
        auto loss = model->loss(x.audio, x.tmpl, x.vertices, ds.train_index(s.subject), mw, rw, &l);
        optimizer.zero_grad();
        loss.backward();
        optimizer.step();
        log = {{"loss", l.loss}, {"loss_motion", l.loss_motion}, {"loss_reg", l.loss_reg}};
      },
      [&](StepLog& log) {
        torch::NoGradGuard ng;
        double sum = 0;
        int64_t n = 0;
        for (const auto& s : ds.samples(data::Split::Val)) {
          auto x = load_sample(ds, s);
          for (int c : ds.conditions_for(s.subject)) {  // seen subject: itself; unseen: every condition
            StageIILosses l;
            model->loss(x.audio, x.tmpl, x.vertices, c, mw, rw, &l);
            sum += l.loss;
            ++n;
          }
        }
        log = {{"loss", n ? sum / static_cast<double>(n) : 0.0}, {"evaluations", static_cast<double>(n)}};
      },
      [&](const std::string& path) { write_state_dict_file(path, stage2_state(model)); });
}

int64_t test_stage2(const io::Config& cfg, const RunOptions& opts) {
  const std::string model_path = resolve_config_path(cfg, cfg.get_string("model_path", ""));
  const std::string out_dir = cfg.get_string("save_folder", "");
  if (model_path.empty()) throw FormatError(cfg.source(), "test needs model_path (pass: model_path FILE)");
  if (out_dir.empty()) throw FormatError(cfg.source(), "test needs save_folder (pass: save_folder DIR)");
  data::Dataset ds(dataset_spec_from(cfg));
  StageIIPaths paths;
  paths.stage2 = model_path;
  CodeTalker model = load_codetalker(cfg, paths);
  model->eval();
  torch::NoGradGuard ng;
  fs::create_directories(out_dir);
  const auto& test = ds.samples(data::Split::Test);
  const auto subjects = cfg.get_string_list("train_subjects");
  int64_t written = 0, total = 0;
  for (const auto& s : test) total += static_cast<int64_t>(ds.conditions_for(s.subject).size());
  Progress progress("test", total, "predictions", opts.quiet);
  for (const auto& s : test) {
    auto x = load_sample(ds, s);
    for (int c : ds.conditions_for(s.subject)) {
      auto pred = model->predict(x.audio, x.tmpl, {c, std::nullopt, 1.0});
      const std::string name = s.stem + "_condition_" + subjects[static_cast<size_t>(c)] + ".npy";
      io::write_npy((fs::path(out_dir) / name).string(), from_tensor(pred));
      progress.update(++written);
    }
  }
  progress.finish();
  return written;
}

}  // namespace codetalker
