#include "codetalker/train/audio_pretrain.h"

#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <filesystem>
#include <random>
#include <set>
#include <sstream>

#include "codetalker/data/synth.h"
#include "codetalker/io/file.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/models/wav2vec2.h"
#include "codetalker/progress.h"

namespace codetalker::train {

namespace fs = std::filesystem;
namespace synth = data::synth;

namespace {

constexpr double kFps = 30.0;  // the stage-II frame rate (VOCASET after [::2])
const synth::Channel kMouth[] = {synth::kJaw, synth::kRound, synth::kSpread, synth::kClose};

struct Clip {
  torch::Tensor audio;    // (1, S) normalised
  torch::Tensor targets;  // (T, 4)
};

// The distinct words of training sentences 1–40 (held-out sentences 41.. are never used).
std::vector<std::string> training_words() {
  std::set<std::string> words;
  const auto& texts = synth::sentence_texts();
  for (size_t i = 0; i < std::min<size_t>(40, texts.size()); ++i) {
    std::stringstream in(texts[i]);
    for (std::string w; in >> w;) {
      std::string clean;
      for (char ch : w)
        if (std::isalpha(static_cast<unsigned char>(ch)) || ch == '\'') clean += char(std::tolower(static_cast<unsigned char>(ch)));
      if (!clean.empty()) words.insert(clean);
    }
  }
  return {words.begin(), words.end()};
}

Clip make_clip(std::mt19937_64& rng, const std::vector<std::string>& words) {
  static const char* kVariants[] = {"m1", "m2", "m3", "m4", "m5", "m6", "m7", "f1", "f2", "f3", "f4", "f5"};
  auto uniform = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
  synth::Voice v;
  v.name = std::string(uniform(0, 1) ? "en" : "en-us") + "+" + kVariants[uniform(0, 11)];
  v.rate = uniform(140, 195);
  v.pitch = uniform(30, 75);
  v.range = uniform(40, 70);
  std::string text;
  const int n = uniform(4, 10);
  for (int i = 0; i < n; ++i) text += (i ? " " : "") + words[size_t(uniform(0, int(words.size()) - 1))];
  synth::Speech s = synth::synthesize(text, v);
  const auto curves = synth::motion_curves(s.phonemes, s.duration(), kFps, synth::Style{}, rng());
  Clip c;
  const auto norm = io::normalize_speech(s.samples);
  c.audio = torch::tensor(norm).unsqueeze(0);
  c.targets = torch::empty({static_cast<int64_t>(curves.size()), 4});
  for (size_t t = 0; t < curves.size(); ++t)
    for (int k = 0; k < 4; ++k) c.targets[int64_t(t)][k] = curves[t][size_t(kMouth[k])];
  return c;
}

}  // namespace

AudioPretrainReport pretrain_audio_encoder(const AudioPretrainOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string cfg_path = o.arch + "/config.json";
  if (!fs::exists(cfg_path)) throw FormatError(o.arch, "no config.json in the wav2vec2 architecture folder");
  if (o.out.empty()) throw Error("pretrain-audio: no output folder");
  if (o.clips < 1 || o.epochs < 1) throw Error("pretrain-audio: clips and epochs must be positive");
  torch::manual_seed(o.seed);
  std::mt19937_64 rng(o.seed);
  const auto words = training_words();
  std::vector<Clip> train, heldout;
  {
    Progress p("synthesise", o.clips + std::max(1, o.clips / 10), "clips", o.quiet);
    for (int i = 0; i < o.clips; ++i, p.step()) train.push_back(make_clip(rng, words));
    for (int i = 0; i < std::max(1, o.clips / 10); ++i, p.step()) heldout.push_back(make_clip(rng, words));
    p.finish();
  }
  Wav2Vec2Model encoder(Wav2Vec2Config::from_json_file(cfg_path));
  torch::nn::Linear head(encoder->config().hidden_size, 4);
  std::vector<torch::Tensor> params = encoder->parameters();
  for (auto& p : head->parameters()) params.push_back(p);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(o.lr).weight_decay(0.01));
  auto predict = [&](const Clip& c) {
    auto h = encoder->forward(c.audio, AudioMode::Vocaset, c.targets.size(0)).last_hidden_state.squeeze(0);
    return head->forward(h.slice(0, 0, c.targets.size(0)));
  };
  AudioPretrainReport r;
  std::vector<size_t> order(train.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  for (int e = 0; e < o.epochs; ++e) {
    encoder->train();
    head->train();
    std::shuffle(order.begin(), order.end(), rng);
    Progress p("pretrain-audio epoch " + std::to_string(e + 1) + "/" + std::to_string(o.epochs),
               static_cast<int64_t>(order.size()), "clips", o.quiet);
    double sum = 0;
    for (size_t i : order) {
      const Clip& c = train[i];
      auto loss = torch::mse_loss(predict(c), c.targets);
      opt.zero_grad();
      loss.backward();
      opt.step();
      sum += loss.item<double>();
      ++r.steps;
      p.step();
    }
    p.finish();
    const double mean = sum / double(order.size());
    if (e == 0) r.first_epoch_loss = mean;
    r.final_epoch_loss = mean;
    if (!o.quiet) std::fprintf(stderr, "pretrain-audio: epoch %d/%d  train MSE %.5f\n", e + 1, o.epochs, mean);
  }
  {
    torch::NoGradGuard ng;
    encoder->eval();
    head->eval();
    std::vector<torch::Tensor> all;
    double err = 0;
    int64_t n = 0;
    for (const Clip& c : heldout) {
      auto y = predict(c);
      err += torch::sum((y - c.targets).pow(2)).item<double>();
      n += c.targets.numel();
      all.push_back(c.targets);
    }
    auto t = torch::cat(all, 0);
    r.heldout_loss = err / double(n);
    r.heldout_variance = torch::mean((t - t.mean(0)).pow(2)).item<double>();
  }
  fs::create_directories(o.out);
  const std::vector<uint8_t> config_bytes = io::read_file(cfg_path);
  io::write_file_atomic(o.out + "/config.json", [&](std::FILE* f) {
    if (std::fwrite(config_bytes.data(), 1, config_bytes.size(), f) != config_bytes.size())
      throw FormatError(o.out + "/config.json", "write failed");
  });
  write_state_dict_file(o.out + "/pytorch_model.bin", state_dict(*encoder), "");
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace codetalker::train
