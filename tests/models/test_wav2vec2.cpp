// wav2vec2 against the original implementation's intermediate outputs.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/models/wav2vec2.h"
#include "golden_cases.h"
#include "test_support.h"

using namespace codetalker;

namespace {

using Case = test::GoldenCase;
using test::max_abs;
using test::npy;

AudioMode audio_mode(const Case& c) { return std::string(c.dataset) == "BIWI" ? AudioMode::BIWI : AudioMode::Vocaset; }

class Wav2Vec2Parity : public ::testing::TestWithParam<Case> {};

TEST_P(Wav2Vec2Parity, IntermediateOutputsMatchTheOriginal) {
  const Case& c = GetParam();
  const std::string g = test::shared_path(std::string("golden/") + c.golden);
  const std::string ck = test::shared_path(std::string("golden/") + c.ckpt);
  if (g.empty() || ck.empty()) CT_SHARED_ABSENT << "shared/golden absent";
  Wav2Vec2Model m = load_wav2vec2(ck + "/facebook/wav2vec2-base-960h", ck + "/" + c.stage2);
  m->eval();
  torch::NoGradGuard ng;
  auto audio = npy(g + "/input/audio_input.npy").reshape({1, -1});
  Wav2Vec2Outputs out = m->forward(audio, audio_mode(c));
  const std::string p = g + "/stage2_predict/";
  struct {
    const char* file;
    torch::Tensor ours;
  } checks[] = {{"w2v_conv_features.npy", out.conv_features},
                {"w2v_projection_in.npy", out.projection_in},
                {"w2v_projection_out.npy", out.projection_out},
                {"w2v_last_hidden_state.npy", out.last_hidden_state}};
  for (auto& ch : checks) {
    auto ref = npy(p + ch.file);
    ASSERT_EQ(ch.ours.sizes(), ref.sizes()) << ch.file;
    EXPECT_LE(max_abs(ch.ours - ref), 1e-4 * max_abs(ref)) << ch.file;
  }
}

INSTANTIATE_TEST_SUITE_P(Golden, Wav2Vec2Parity, ::testing::ValuesIn(test::kGoldenCases), test::golden_case_name);

TEST(Wav2Vec2, InterpolatedLengthIsEvaluatedInDoublePrecision) {
  EXPECT_EQ(frames_30fps(205), 122);  // not 205*3//5 = 123
  EXPECT_EQ(frames_30fps(100), 60);
}

TEST(Wav2Vec2, BuiltInArchitectureIsBase960h) {
  Wav2Vec2Config c;
  EXPECT_EQ(c.receptive_field(), 400);
  EXPECT_EQ(c.conv_frames(16000), 49);
  Wav2Vec2Model m(c);
  int64_t n = 0;
  for (auto& p : m->parameters()) n += p.numel();
  EXPECT_EQ(n, 94371712);  // Wav2Vec2Model base: 94.4M parameters
}

TEST(Wav2Vec2, HuggingFaceFolderLoadsAndNewerWeightNormSpellingIsAccepted) {
  const std::string ck = test::shared_path("golden/ckpt-tiny-100/facebook/wav2vec2-base-960h");
  if (ck.empty()) CT_SHARED_ABSENT << "shared/golden absent";
  Wav2Vec2Model a = load_wav2vec2(ck);
  NamedArrays renamed;
  for (auto& kv : read_hf_weights(ck)) {
    std::string k = kv.first;
    auto at = k.find("weight_g");
    if (at != std::string::npos) k = k.substr(0, at) + "parametrizations.weight.original0";
    at = k.find("weight_v");
    if (at != std::string::npos) k = k.substr(0, at) + "parametrizations.weight.original1";
    renamed.emplace_back("wav2vec2." + k, kv.second);  // as a Wav2Vec2ForCTC file
  }
  renamed.emplace_back("lm_head.weight", io::Array::zeros(io::DType::F32, {32, 32}));
  Wav2Vec2Model b(Wav2Vec2Config::from_json_file(ck + "/config.json"));
  load_wav2vec2_weights(b, renamed, "renamed");
  a->eval();
  b->eval();
  torch::NoGradGuard ng;
  auto x = torch::randn({1, 4000});
  EXPECT_TRUE(torch::equal(a->forward(x, AudioMode::Vocaset).last_hidden_state,
                           b->forward(x, AudioMode::Vocaset).last_hidden_state));
}

TEST(Wav2Vec2, TooShortAudioIsAClearError) {
  Wav2Vec2Config c;
  c.conv_dim = std::vector<int64_t>(7, 8);
  c.hidden_size = 16;
  c.num_attention_heads = 2;
  c.num_hidden_layers = 1;
  c.intermediate_size = 16;
  Wav2Vec2Model m(c);
  m->eval();
  try {
    m->forward(torch::zeros({1, 399}), AudioMode::Vocaset);
    FAIL() << "no error";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("audio too short"), std::string::npos) << e.what();
  }
}

}  // namespace
