// A tiny dataset in the VOCASET layout, generated in the test (with the LVE/FDD
// region files), and the config overrides that fit tiny models to it. Header-only and
// LibTorch-based: for test_models.
#pragma once

#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "codetalker/io/audio.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/models/codetalker.h"
#include "codetalker/models/state_dict.h"
#include "test_support.h"

namespace codetalker::test {

constexpr int64_t kTinyVerts = 30;
inline const std::vector<std::string>& tiny_train_subjects() {
  static const std::vector<std::string> s = {"SubjA_TA", "SubjB_TA", "SubjC_TA"};
  return s;
}

// Templates, 60 fps motion (a jaw-like oscillation whose speed follows the audio
// envelope) and 1.2 s of 16 kHz audio per sequence; subjects SubjA/B/C_TA (train),
// SubjVal_TA, SubjTest_TA, sentences 21 and 22.
inline std::string make_tiny_dataset(const std::string& name) {
  namespace fs = std::filesystem;
  const std::string root = temp_dir(name);
  fs::create_directories(root + "/wav");
  fs::create_directories(root + "/vertices_npy");
  fs::create_directories(root + "/regions");
  std::ofstream(root + "/regions/lve.txt") << "20, 21, 22, 23, 24, 25";
  std::ofstream(root + "/regions/fdd.txt") << "0, 1, 2, 3, 4, 5, 6, 7";
  std::map<std::string, io::Array> templates;
  std::vector<std::string> subjects = tiny_train_subjects();
  subjects.push_back("SubjVal_TA");
  subjects.push_back("SubjTest_TA");
  torch::manual_seed(3);
  for (size_t s = 0; s < subjects.size(); ++s) {
    auto tmpl = torch::randn({kTinyVerts, 3}) * 0.05;
    templates[subjects[s]] = from_tensor(tmpl);
    for (int sent : {21, 22}) {
      const std::string stem = subjects[s] + "_sentence" + std::to_string(sent);
      const int64_t samples = 19200, frames = 72;  // 1.2 s: 60 fps file -> 36 frames after [::2]
      std::vector<float> audio(samples);
      for (int64_t i = 0; i < samples; ++i)
        audio[i] = 0.3f * std::sin(2 * M_PI * (150 + 40 * s) * i / 16000.0) * std::sin(M_PI * i / samples * (sent - 19));
      io::write_wav(root + "/wav/" + stem + ".wav", audio, 16000);
      auto t = torch::arange(frames, torch::kFloat).unsqueeze(1) / 60.0;
      auto open = 0.01 * torch::sin(2 * M_PI * (1.5 + 0.5 * s) * t);  // (T,1)
      auto offsets = open * torch::linspace(0, 1, kTinyVerts * 3).unsqueeze(0);
      auto seq = tmpl.reshape({1, -1}) + offsets;
      io::write_npy(root + "/vertices_npy/" + stem + ".npy", from_tensor(seq));
    }
  }
  io::pickle::save_array_dict(root + "/templates.pkl", templates);
  return root;
}

// KEY VALUE overrides that fit a model to the tiny dataset (keys of both stage configs).
inline std::vector<std::string> tiny_model_overrides(const std::string& root) {
  std::string train;
  for (const auto& s : tiny_train_subjects()) train += (train.empty() ? "" : " ") + s;
  return {"data_root", root, "train_subjects", "'" + train + "'", "val_subjects", "SubjVal_TA", "test_subjects",
          "SubjTest_TA", "hidden_size", "32", "num_hidden_layers", "1", "num_attention_heads", "4",
          "intermediate_size", "48", "face_quan_num", "4", "zquant_dim", "8", "n_embed", "16",
          "eval_freq", "1", "print_freq", "1"};
}

// tiny_model_overrides, saving to `out`.
inline std::vector<std::string> tiny_overrides(const std::string& root, const std::string& out) {
  auto o = tiny_model_overrides(root);
  o.insert(o.end(), {"save_path", out});
  return o;
}

// A tiny wav2vec2 architecture folder as Hugging Face writes it (config.json only:
// the speech encoder starts from random weights).
inline std::string write_tiny_wav2vec2_config(const std::string& dir) {
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/config.json") << R"({"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2,
      "intermediate_size": 32, "conv_dim": [16,16,16,16,16,16,16], "num_conv_pos_embedding_groups": 4,
      "layerdrop": 0.0, "mask_time_prob": 0.05})";
  return dir;
}

// A small stage-II model (F 32, 1 layer, stage I D 32 / H 4 / C 8 / N 16, wav2vec2 width 16) for V = 10.
inline CodeTalkerConfig small_stage2_config(Variant dataset = Variant::Vocaset) {
  CodeTalkerConfig c;
  c.dataset = dataset;
  c.feature_dim = 32;
  c.vertice_dim = 30;
  c.num_layers = 1;
  c.n_head = 4;
  c.n_subjects = 2;
  c.vq.in_dim = 30;
  c.vq.hidden_size = 32;
  c.vq.num_hidden_layers = 1;
  c.vq.num_attention_heads = 4;
  c.vq.intermediate_size = 48;
  c.vq.face_quan_num = 4;
  c.vq.zquant_dim = 8;
  c.vq.n_embed = 16;
  c.wav2vec2.hidden_size = 16;
  c.wav2vec2.num_hidden_layers = 1;
  c.wav2vec2.num_attention_heads = 2;
  c.wav2vec2.intermediate_size = 32;
  c.wav2vec2.conv_dim = std::vector<int64_t>(7, 16);
  return c;
}

}  // namespace codetalker::test
