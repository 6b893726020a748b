// Pretraining the small speech encoder on synthetic speech (the bundled demo model's
// first step): a reduced run learns (the loss goes down), and its folder is a
// wav2vec2 folder the model loader reads back with the same weights.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "codetalker/models/state_dict.h"
#include "codetalker/models/wav2vec2.h"
#include "codetalker/train/audio_pretrain.h"
#include "test_support.h"

using namespace codetalker;

TEST(AudioPretrain, LossGoesDownAndTheFolderLoadsAsAWav2Vec2Model) {
  train::AudioPretrainOptions o;
  o.arch = test::source_dir() + "/config/synth/wav2vec2";
  o.out = test::temp_dir("audio-pretrain") + "/w2v";
  o.clips = 12;
  o.epochs = 4;
  o.lr = 1e-3;
  o.quiet = true;
  const auto r = train::pretrain_audio_encoder(o);
  EXPECT_EQ(r.steps, 48);
  EXPECT_LT(r.final_epoch_loss, r.first_epoch_loss);
  EXPECT_GT(r.heldout_variance, 0);
  EXPECT_TRUE(std::isfinite(r.heldout_loss));
  ASSERT_TRUE(std::filesystem::exists(o.out + "/config.json"));
  Wav2Vec2Model m = load_wav2vec2(o.out);
  const auto saved = read_state_dict_file(o.out + "/pytorch_model.bin");
  ASSERT_FALSE(saved.empty());
  for (const auto& [name, array] : saved)
    if (name == "feature_projection.projection.weight") {
      EXPECT_TRUE(torch::equal(m->named_parameters()[name], to_tensor(array)));
      return;
    }
  ADD_FAILURE() << "feature_projection.projection.weight not in the saved encoder";
}

TEST(AudioPretrain, RejectsAFolderWithoutConfig) {
  train::AudioPretrainOptions o;
  o.arch = test::temp_dir("audio-pretrain-bad");
  o.out = o.arch + "/out";
  try {
    train::pretrain_audio_encoder(o);
    FAIL() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("no config.json"), std::string::npos) << e.what();
  }
}
