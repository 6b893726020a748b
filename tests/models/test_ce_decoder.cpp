// The cross-entropy alternative cross-modal decoder (supplement Table 3, docs/CE_DECODER.md):
// shapes and state-dict names, causality of the masks, teacher forcing = step-by-step
// decoding, sampling, where each loss variant's gradient goes, and a tiny training run.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <set>

#include "codetalker/io/error.h"
#include "codetalker/models/codetalker_ce.h"
#include "codetalker/models/state_dict.h"
#include "tiny_dataset.h"

using namespace codetalker;

namespace {

constexpr int64_t kH = 3, kN = 8, kC = 4, kF = 16, kV3 = 18;

// Smaller still, two layers, a short period (so 40 frames wrap it often), no dropout.
CodeTalkerConfig tiny_config() {
  CodeTalkerConfig c = test::small_stage2_config();
  c.feature_dim = kF;
  c.vertice_dim = c.vq.in_dim = kV3;
  c.vq.hidden_size = kH * kC;  // stage I (VOCASET layout): H·C = D
  c.period = 4;
  c.num_layers = 2;
  c.dropout = c.vq.dropout = 0;
  c.vq.face_quan_num = kH;
  c.vq.n_embed = kN;
  c.vq.zquant_dim = kC;
  c.wav2vec2.num_conv_pos_embeddings = 16;
  c.wav2vec2.num_conv_pos_embedding_groups = 4;
  c.wav2vec2.set_all_dropout(0);
  return c;
}

// A model whose output head is not zero (the zero start makes every logit 0).
CodeTalkerCE random_model(uint64_t seed = 7) {
  torch::manual_seed(seed);
  CodeTalkerCE m(tiny_config());
  torch::NoGradGuard g;
  m->logit_map->weight.normal_(0, 0.5);
  m->logit_map->bias.normal_(0, 0.1);
  return m;
}

double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }

// Audio for T VOCASET frames (30 fps at 16 kHz) and a smooth motion of T frames.
torch::Tensor audio_for(int64_t T, double f = 220) {
  const int64_t L = T * 16000 / 30;
  auto i = torch::arange(L, torch::kFloat);
  auto a = 0.3 * torch::sin(i * (2 * M_PI * f / 16000.0)) * torch::sin(i * (M_PI * 3.0 / static_cast<double>(L)));
  return ((a - a.mean()) / (a.std() + 1e-7)).unsqueeze(0);
}

torch::Tensor motion_for(int64_t T, double speed) {
  auto t = torch::arange(T, torch::kFloat).unsqueeze(1) / 30.0;
  auto basis = torch::linspace(-1, 1, kV3).unsqueeze(0);
  return (torch::sin(t * (2 * M_PI * speed)) * basis + 0.5 * torch::cos(t * (2 * M_PI * 0.7 * speed)) * basis.pow(2))
      .unsqueeze(0);
}

}  // namespace

TEST(CEDecoder, ShapesStateDictNamesAndAUniformStart) {
  torch::manual_seed(1);
  CodeTalkerCE m(tiny_config());
  std::map<std::string, std::vector<int64_t>> shapes;
  for (auto& kv : module_state(*m)) shapes[kv.first] = kv.second.sizes().vec();
  EXPECT_EQ(shapes.at("code_embedding.weight"), (std::vector<int64_t>{kN + 1, kC}));  // + the start token
  EXPECT_EQ(shapes.at("code_map.weight"), (std::vector<int64_t>{kF, kH * kC}));
  EXPECT_EQ(shapes.at("logit_map.weight"), (std::vector<int64_t>{kH * kN, kF}));
  EXPECT_EQ(shapes.at("learnable_style_emb.weight"), (std::vector<int64_t>{2, kF}));
  EXPECT_EQ(shapes.at("transformer_decoder.layers.1.self_attn.in_proj_weight"), (std::vector<int64_t>{3 * kF, kF}));
  EXPECT_TRUE(shapes.count("PPE.pe"));
  EXPECT_TRUE(shapes.count("audio_feature_map.weight"));
  EXPECT_TRUE(shapes.count("autoencoder.quantize.embedding.weight"));
  EXPECT_FALSE(shapes.count("vertice_map.weight"));  // the regression model's input and output maps
  EXPECT_FALSE(shapes.count("feat_map.weight"));
  for (auto& p : m->autoencoder->parameters()) EXPECT_FALSE(p.requires_grad());

  m->eval();
  torch::NoGradGuard ng;
  const int64_t T = 10;
  auto memory = torch::randn({1, T, kF});
  auto codes = torch::randint(kN, {T, kH}, torch::kLong);
  auto lg = m->logits(memory, codes, m->style_embedding({1, std::nullopt, 1.0}));
  EXPECT_EQ(lg.sizes(), (std::vector<int64_t>{T, kH, kN}));
  EXPECT_EQ(max_abs(lg), 0.0);  // zero-initialised head: uniform, CE = log N
  CELosses l;
  m->loss(audio_for(T), torch::zeros({1, kV3}), motion_for(T, 1.0), 0, {}, &l);
  EXPECT_NEAR(l.ce, std::log(static_cast<double>(kN)), 1e-5);
  EXPECT_EQ(l.frames_used, T);
  // predict: (T, V*3) from the audio's frame count; greedy codes are in range.
  CETrace tr;
  auto out = m->predict(audio_for(T), torch::zeros({kV3}), {0, std::nullopt, 1.0}, {}, &tr);
  EXPECT_EQ(out.sizes(), (std::vector<int64_t>{m->frames_for_samples(audio_for(T).size(1)), kV3}));
  EXPECT_EQ(tr.indices.size(0), out.size(0));
  EXPECT_EQ(tr.indices.size(1), kH);
  EXPECT_EQ(tr.logits.sizes(), (std::vector<int64_t>{out.size(0), kH, kN}));
  // Bad sizes and settings are clear errors.
  EXPECT_THROW(m->predict(audio_for(T), torch::zeros({kV3 + 3}), {0, std::nullopt, 1.0}), Error);
  EXPECT_THROW(m->predict(audio_for(T), torch::zeros({kV3}), {0, std::nullopt, 1.0}, {-1.0, 1.0, 0}), Error);
  EXPECT_THROW(m->predict(audio_for(T), torch::zeros({kV3}), {0, std::nullopt, 1.0}, {1.0, 0.0, 0}), Error);
  EXPECT_THROW(m->loss(audio_for(T), torch::zeros({1, kV3}), motion_for(T, 1.0), 0, {0, 0, 0}, nullptr), Error);
  CodeTalkerConfig qf = tiny_config();
  qf.vq.quant_factor = 1;
  EXPECT_THROW(CodeTalkerCE{qf}, Error);
}

TEST(CEDecoder, LogitsOfAFrameDependOnlyOnEarlierCodesAndItsOwnAudio) {
  CodeTalkerCE m = random_model();
  m->eval();
  torch::NoGradGuard ng;
  const int64_t T = 14, k = 6;
  auto memory = torch::randn({1, T, kF});
  auto codes = torch::randint(kN, {T, kH}, torch::kLong);
  auto style = m->style_embedding({0, std::nullopt, 1.0});
  auto base = m->logits(memory, codes, style);
  // Codes of frame k are the input of frame k+1: rows ≤ k unchanged, row k+1 changes.
  auto c2 = codes.clone();
  c2[k] = (c2[k] + 1).remainder(kN);
  auto l2 = m->logits(memory, c2, style);
  EXPECT_LE(max_abs(l2.slice(0, 0, k + 1) - base.slice(0, 0, k + 1)), 1e-6);
  EXPECT_GT(max_abs(l2[k + 1] - base[k + 1]), 1e-3);
  // Audio row k (VOCASET alignment: frame k sees audio step k only): rows < k unchanged, row k changes.
  auto m2 = memory.clone();
  m2[0][k] += 1.0;
  auto l3 = m->logits(m2, codes, style);
  EXPECT_LE(max_abs(l3.slice(0, 0, k) - base.slice(0, 0, k)), 1e-6);
  EXPECT_GT(max_abs(l3[k] - base[k]), 1e-3);
}

TEST(CEDecoder, TeacherForcedLogitsEqualStepByStepDecodingFedItsOwnCodes) {
  CodeTalkerCE m = random_model();
  m->eval();
  torch::NoGradGuard ng;
  // 40 frames: past the PPE/bias period (4) many times and past the caches' first growth (16 rows).
  const int64_t T = 40;
  auto memory = torch::randn({1, T, kF});
  auto style = m->style_embedding({1, 0, 0.3});
  torch::Tensor steps;
  auto greedy = m->generate(memory, style, T, {}, &steps);
  ASSERT_EQ(greedy.sizes(), (std::vector<int64_t>{T, kH}));
  auto tf = m->logits(memory, greedy, style);  // one forward with the shifted greedy codes
  EXPECT_LE(max_abs(tf - steps), 1e-5);
  EXPECT_TRUE(torch::equal(tf.argmax(-1), greedy));
  EXPECT_GT(std::set<int64_t>(greedy.data_ptr<int64_t>(), greedy.data_ptr<int64_t>() + greedy.numel()).size(), 1u);

  // Sampling: a seed fixes the draw; another seed draws otherwise; a tiny nucleus is greedy.
  auto s1 = m->generate(memory, style, T, {1.0, 1.0, 11});
  EXPECT_TRUE(torch::equal(s1, m->generate(memory, style, T, {1.0, 1.0, 11})));
  EXPECT_FALSE(torch::equal(s1, m->generate(memory, style, T, {1.0, 1.0, 12})));
  EXPECT_FALSE(torch::equal(s1, greedy));
  EXPECT_TRUE(torch::equal(m->generate(memory, style, T, {1.0, 1e-6, 5}), greedy));
  // Sampled codes are teacher-forcing consistent too: their logits are the one-pass ones.
  torch::Tensor sl;
  auto s3 = m->generate(memory, style, T, {2.0, 0.9, 3}, &sl);
  EXPECT_LE(max_abs(m->logits(memory, s3, style) - sl), 1e-5);
}

TEST(CEDecoder, EachLossVariantSendsGradientsOnlyWhereItShould) {
  const int64_t T = 12;
  auto audio = audio_for(T);
  auto tmpl = torch::zeros({1, kV3});
  auto vertices = motion_for(T, 1.3);
  auto grads = [&](const CEWeights& w) {
    CodeTalkerCE m = random_model(21);
    m->train();
    m->zero_grad();
    CELosses l;
    m->loss(audio, tmpl, vertices, 1, w, &l).backward();
    EXPECT_TRUE(std::isfinite(l.loss));
    std::map<std::string, torch::Tensor> g;
    for (auto& kv : m->named_parameters()) {
      if (kv.key().rfind("autoencoder.", 0) == 0) {
        EXPECT_FALSE(kv.value().grad().defined()) << "frozen stage I got a gradient: " << kv.key();
      }
      g[kv.key()] = kv.value().grad().defined() ? kv.value().grad().clone() : torch::Tensor();
    }
    return std::make_pair(g, l);
  };
  auto [ce, lce] = grads({1, 0, 0});
  auto [reg, lreg] = grads({0, 1, 0});
  auto [mot, lmot] = grads({0, 0, 1});
  auto [all, lall] = grads({1, 1, 1});
  // The same model and data: every variant reports the same terms; the loss is their weighted sum.
  EXPECT_NEAR(lce.ce, lreg.ce, 1e-6);
  EXPECT_NEAR(lce.loss, lce.ce, 1e-6);
  EXPECT_NEAR(lreg.loss, lreg.loss_reg, 1e-6);
  EXPECT_NEAR(lmot.loss, lmot.loss_motion, 1e-6);
  EXPECT_NEAR(lall.loss, lall.ce + lall.loss_reg + lall.loss_motion, 1e-5);
  for (const char* p : {"logit_map.weight", "logit_map.bias", "code_map.weight", "code_embedding.weight",
                        "learnable_style_emb.weight", "audio_feature_map.weight",
                        "transformer_decoder.layers.0.linear1.weight"}) {
    // Each term alone reaches the trainable decoder: L_reg and L_motion through the soft features.
    for (auto* g : {&ce, &reg, &mot}) {
      ASSERT_TRUE(g->at(p).defined()) << p;
      EXPECT_GT(max_abs(g->at(p)), 0) << p;
    }
    // Different objectives, different gradients; the full loss sums them.
    EXPECT_GT(max_abs(ce.at(p) - reg.at(p)), 1e-9) << p;
    EXPECT_LE(max_abs(all.at(p) - (ce.at(p) + reg.at(p) + mot.at(p))), 1e-4 * max_abs(all.at(p)) + 1e-7) << p;
  }
  // Only the style of the sample's subject (1) is trained.
  EXPECT_EQ(max_abs(ce.at("learnable_style_emb.weight")[0]), 0.0);
  // The speech encoder's conv feature extractor stays frozen as in CodeTalker.
  for (auto& kv : ce) {
    if (kv.first.rfind("audio_encoder.feature_extractor.", 0) == 0) {
      EXPECT_FALSE(kv.second.defined()) << kv.first;
    }
  }
}

TEST(CEDecoder, TinyTrainingRunLearnsTheCodesFarBelowLogN) {
  torch::manual_seed(5);
  CodeTalkerConfig c = tiny_config();
  CodeTalkerCE m(c);
  // Three sequences of different speeds and speech; the frozen (random) stage-I encoder gives the targets.
  struct Seq {
    torch::Tensor audio, vertices;
    int64_t subject;
  };
  std::vector<Seq> data;
  for (int s = 0; s < 3; ++s) data.push_back({audio_for(24, 180 + 60 * s), motion_for(24, 0.8 + 0.6 * s), s % 2});
  // The codes' marginal entropy: what a model that ignores speech and past codes can reach.
  std::vector<double> hist(kN, 0);
  for (auto& d : data) {
    auto idx = m->target_codes(d.vertices);
    for (int64_t i = 0; i < idx.numel(); ++i) hist[static_cast<size_t>(idx.view({-1})[i].item<int64_t>())] += 1;
  }
  double total = 0, entropy = 0;
  for (double h : hist) total += h;
  for (double h : hist)
    if (h > 0) entropy -= h / total * std::log(h / total);
  ASSERT_GT(entropy, 0.4 * std::log(static_cast<double>(kN))) << "targets too uniform to test learning";

  std::vector<torch::Tensor> trainable;
  for (auto& p : m->parameters())
    if (p.requires_grad()) trainable.push_back(p);
  torch::optim::Adam opt(trainable, torch::optim::AdamOptions(3e-3));
  m->train();
  auto mean_ce = [&](double* acc) {
    torch::NoGradGuard ng;
    m->eval();
    double sum = 0, a = 0;
    for (auto& d : data) {
      CELosses l;
      m->loss(d.audio, torch::zeros({1, kV3}), d.vertices, d.subject, {}, &l);
      sum += l.ce;
      a += l.accuracy;
    }
    m->train();
    if (acc) *acc = a / static_cast<double>(data.size());
    return sum / static_cast<double>(data.size());
  };
  const double start = mean_ce(nullptr);
  for (int step = 0; step < 150; ++step) {
    auto& d = data[static_cast<size_t>(step) % data.size()];
    auto loss = m->loss(d.audio, torch::zeros({1, kV3}), d.vertices, d.subject, {1, 1, 1}, nullptr);
    opt.zero_grad();
    loss.backward();
    opt.step();
  }
  double acc = 0;
  const double end = mean_ce(&acc);
  const double logn = std::log(static_cast<double>(kN));
  RecordProperty("ce_start", std::to_string(start));
  RecordProperty("ce_end", std::to_string(end));
  RecordProperty("accuracy", std::to_string(acc));
  std::printf("tiny CE run: CE %.4f -> %.4f (log N = %.4f, marginal entropy %.4f), accuracy %.3f\n", start, end, logn,
              entropy, acc);
  EXPECT_NEAR(start, logn, 1e-5);
  EXPECT_LT(end, 0.25 * logn);
  EXPECT_LT(end, 0.5 * entropy);  // context (past codes, speech) is used, not just the code frequencies
  EXPECT_GT(acc, 0.8);
}
