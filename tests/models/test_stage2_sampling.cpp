// Stage II's scheduled sampling (`scheduled_sampling`, issue 20: the bundled model's exposure
// bias): with probability 1 the previous-frame inputs of the training forward are exactly the
// frames predict() feeds back, with 0 the released teacher forcing, and the model's modes are
// left as they were.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "codetalker/models/codetalker.h"
#include "tiny_dataset.h"

using namespace codetalker;

namespace {

CodeTalkerConfig tiny_config() {
  CodeTalkerConfig c = test::small_stage2_config();
  c.dropout = c.vq.dropout = 0;
  c.wav2vec2.num_conv_pos_embeddings = 16;
  c.wav2vec2.num_conv_pos_embedding_groups = 4;
  c.wav2vec2.set_all_dropout(0);
  return c;
}

// The released zero start of feat_map makes every prediction the same code: a random head instead.
CodeTalker random_model() {
  torch::manual_seed(3);
  CodeTalker m(tiny_config());
  torch::NoGradGuard g;
  m->feat_map->weight.normal_(0, 0.5);
  return m;
}

torch::Tensor audio_for(int64_t T) {  // T VOCASET frames of 16 kHz speech-like noise
  torch::manual_seed(5);
  auto a = torch::randn({1, T * 16000 / 30}) * torch::sin(torch::linspace(0, 3 * M_PI, T * 16000 / 30));
  return (a - a.mean()) / a.std();
}

}  // namespace

TEST(Stage2ScheduledSampling, OwnFramesAreThePredictFramesAndZeroIsTeacherForcing) {
  CodeTalker m = random_model();
  m->train();
  const int64_t V3 = m->config().vertice_dim;
  auto audio = audio_for(20);
  torch::manual_seed(9);
  auto tmpl = torch::randn({1, V3}) * 0.1;
  PredictTrace tr;
  torch::Tensor pred;
  {
    torch::NoGradGuard g;
    m->eval();
    pred = m->predict(audio, tmpl, {1, std::nullopt, 1.0}, &tr);
    m->train();
  }
  const int64_t T = pred.size(0);
  ASSERT_GT(T, 5);
  // Vertices whose frames are the ones predict() fed back: teacher forcing on them and sampling
  // with probability 1 see the same inputs, so the losses agree.
  auto own = (tr.step_frames + tmpl).unsqueeze(0);
  StageIILosses tf, ss;
  m->loss(audio, tmpl, own, 1, 1.0, 1.0, &tf, 0.0);
  m->loss(audio, tmpl, own, 1, 1.0, 1.0, &ss, 1.0);
  EXPECT_NEAR(ss.loss_reg, tf.loss_reg, 1e-5 * tf.loss_reg);
  EXPECT_NEAR(ss.loss_motion, tf.loss_motion, 1e-5 * tf.loss_motion + 1e-12);
  EXPECT_TRUE(m->is_training());              // the no-gradient run switched back to training mode
  EXPECT_FALSE(m->autoencoder->is_training());  // and kept the frozen stage I in eval mode

  // Other vertices: their previous frames (teacher forcing) are not the model's, so the two differ.
  auto other = tmpl.unsqueeze(1) + 0.05 * torch::sin(torch::arange(T * V3, torch::kFloat).view({1, T, V3}) * 0.37);
  StageIILosses tf2, ss2;
  m->loss(audio, tmpl, other, 1, 1.0, 1.0, &tf2, 0.0);
  m->loss(audio, tmpl, other, 1, 1.0, 1.0, &ss2, 1.0);
  EXPECT_GT(std::abs(ss2.loss_reg - tf2.loss_reg), 1e-3 * tf2.loss_reg);
  // Sampling with probability 0 draws nothing: the released teacher-forced loss, bit for bit.
  StageIILosses def;
  m->loss(audio, tmpl, other, 1, 1.0, 1.0, &def);
  EXPECT_EQ(def.loss, tf2.loss);
}
