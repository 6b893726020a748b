// The incremental streaming wav2vec2 (models/wav2vec2_stream.h) against the offline encoder
// on the golden clips and checkpoints (../shared/golden).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/models/wav2vec2_stream.h"
#include "golden_cases.h"
#include "test_support.h"

using namespace codetalker;

namespace {

using test::max_abs;
using test::npy;

class Wav2Vec2StreamGolden : public ::testing::TestWithParam<test::GoldenCase> {
 protected:
  void SetUp() override {
    const auto& c = GetParam();
    const std::string g = test::shared_path(std::string("golden/") + c.golden);
    const std::string ck = test::shared_path(std::string("golden/") + c.ckpt);
    if (g.empty() || ck.empty()) CT_SHARED_ABSENT << "shared/golden absent";
    model_ = load_wav2vec2(ck + "/facebook/wav2vec2-base-960h", ck + "/" + c.stage2);
    model_->eval();
    mode_ = std::string(c.dataset) == "BIWI" ? AudioMode::BIWI : AudioMode::Vocaset;
    auto raw = npy(g + "/input/audio_raw.npy").reshape({-1}).contiguous();
    raw_.assign(raw.data_ptr<float>(), raw.data_ptr<float>() + raw.numel());
    const auto norm = io::normalize_speech(raw_);
    torch::NoGradGuard ng;
    offline_ = model_->forward(torch::tensor(norm).unsqueeze(0), mode_);
  }
  int64_t total_rows() const { return offline_.last_hidden_state.size(1); }
  Wav2Vec2Stream::Options options(int64_t context_rows = 100000) const {
    Wav2Vec2Stream::Options o;
    o.mode = mode_;
    o.context_rows = context_rows;
    return o;
  }
  // The golden clip as infer::Streamer encodes it: blocks of `chunk` units, each once `la` units
  // of audio beyond it are there (VOCASET units 0.1 s = 3 rows, BIWI 0.04 s = 2 rows).
  torch::Tensor streamed(Wav2Vec2Stream& s, int64_t chunk, int64_t la) const {
    const int64_t unit = mode_ == AudioMode::BIWI ? 640 : 1600, rows = mode_ == AudioMode::BIWI ? 2 : 3, tail = 80;
    const auto n = static_cast<int64_t>(raw_.size());
    std::vector<torch::Tensor> parts;
    int64_t fed = 0;
    for (int64_t u = 0; (u + chunk + la) * unit + tail <= n; u += chunk) {
      const int64_t a1 = (u + chunk + la) * unit + tail;
      s.feed(raw_.data() + fed, a1 - fed);
      fed = a1;
      parts.push_back(s.encode(chunk * rows));
    }
    s.feed(raw_.data() + fed, n - fed);
    parts.push_back(s.finish(total_rows()));
    return torch::cat(parts, 0);
  }
  Wav2Vec2Model model_{nullptr};
  AudioMode mode_ = AudioMode::Vocaset;
  std::vector<float> raw_;
  Wav2Vec2Outputs offline_;
};

// Fed the whole clip and finished with nothing committed, the stream is the offline encoder
// (its GroupNorm statistics are the clip's, its interpolation the offline one): float rounding.
TEST_P(Wav2Vec2StreamGolden, TheWholeClipInOneCallIsTheOfflineEncoder) {
  Wav2Vec2Stream s(model_, options());
  s.feed(raw_.data(), static_cast<int64_t>(raw_.size()));
  auto conv = s.conv_features();
  auto ref_conv = offline_.conv_features[0].transpose(0, 1);
  ASSERT_EQ(conv.sizes(), ref_conv.sizes());
  EXPECT_LE(max_abs(conv - ref_conv), 1e-5 * max_abs(ref_conv));
  auto rows = s.finish(total_rows());
  auto ref = offline_.last_hidden_state[0];
  ASSERT_EQ(rows.sizes(), ref.sizes());
  EXPECT_LE(max_abs(rows - ref), 1e-4 * max_abs(ref));
  EXPECT_EQ(s.rows_committed(), total_rows());
  EXPECT_EQ(s.finish(total_rows()).size(0), 0);  // nothing left
}

// The conv stack is exact piece by piece: with the clip's GroupNorm statistics given, the
// 50 Hz features fed in uneven pieces equal the offline ones (float rounding).
TEST_P(Wav2Vec2StreamGolden, ConvFeaturesInPiecesEqualTheOfflineOnesGivenTheStatistics) {
  torch::NoGradGuard ng;
  const auto& c = model_->config();
  ASSERT_FALSE(c.conv_bias);
  auto w0 = model_->named_parameters()["feature_extractor.conv_layers.0.conv.weight"];
  auto z = torch::conv1d(torch::tensor(raw_).view({1, 1, -1}), w0, {}, c.conv_stride[0])[0].to(torch::kDouble);
  auto stats = std::make_shared<Wav2Vec2Stream::GroupNormStats>();
  stats->mean = z.mean(1);
  stats->var = z.var(1, /*unbiased=*/false);
  stats->audio_var = torch::tensor(raw_).to(torch::kDouble).var(/*unbiased=*/false).item<double>();
  auto o = options();
  o.fixed_stats = stats;
  Wav2Vec2Stream s(model_, o);
  const int64_t pieces[] = {17, 333, 1000, 4001, 5, 2600};
  for (int64_t at = 0, k = 0; at < static_cast<int64_t>(raw_.size()); ++k) {
    const int64_t n = std::min<int64_t>(pieces[k % 6], static_cast<int64_t>(raw_.size()) - at);
    s.feed(raw_.data() + at, n);
    at += n;
  }
  auto conv = s.conv_features();
  auto ref = offline_.conv_features[0].transpose(0, 1);
  ASSERT_EQ(conv.sizes(), ref.sizes());
  EXPECT_LE(max_abs(conv - ref), 1e-5 * max_abs(ref));
  // Running statistics differ (the first pieces are normalised with the statistics of little audio).
  Wav2Vec2Stream running(model_, options());
  for (int64_t at = 0, k = 0; at < static_cast<int64_t>(raw_.size()); ++k) {
    const int64_t n = std::min<int64_t>(pieces[k % 6], static_cast<int64_t>(raw_.size()) - at);
    running.feed(raw_.data() + at, n);
    at += n;
  }
  EXPECT_GT(max_abs(running.conv_features() - ref), 1e-3 * max_abs(ref));
  // Wrongly sized statistics are refused.
  stats->mean = stats->mean.slice(0, 1);
  EXPECT_THROW(Wav2Vec2Stream(model_, o), Error);
}

// Streamed as infer::Streamer does at its defaults (0.1 s blocks; look-ahead 0.1 s VOCASET,
// 0.16 s BIWI), with a context longer than the clip: every row within a bound of the offline
// encoder's (measured: see the printout; the bound is the documented one).
TEST_P(Wav2Vec2StreamGolden, StreamedRowsStayNearTheOfflineEncoder) {
  Wav2Vec2Stream s(model_, options());
  const bool biwi = mode_ == AudioMode::BIWI;
  auto rows = streamed(s, biwi ? 2 : 1, biwi ? 4 : 1);
  auto ref = offline_.last_hidden_state[0];
  ASSERT_EQ(rows.sizes(), ref.sizes());
  const double scale = max_abs(ref), dev = max_abs(rows - ref) / scale;
  const double mean_dev = (rows - ref).abs().mean().item<double>() / ref.abs().mean().item<double>();
  std::printf("streamed rows vs offline: max |diff| %.3e of max |row|, mean |diff| %.3e of mean |row|\n", dev, mean_dev);
  EXPECT_LE(dev, 0.5);
  EXPECT_LE(mean_dev, 0.2);
  // A bounded context (1 s) stays near too.
  Wav2Vec2Stream b(model_, options(biwi ? 50 : 30));
  auto brows = streamed(b, biwi ? 2 : 1, biwi ? 4 : 1);
  EXPECT_LE(max_abs(brows - ref) / scale, 0.5);
}

// Row counts: the stream ends with the offline row count, committed once each.
TEST_P(Wav2Vec2StreamGolden, CommitsEveryRowOnce) {
  Wav2Vec2Stream s(model_, options(10));
  auto rows = streamed(s, 1, 0);
  EXPECT_EQ(rows.size(0), total_rows());
  EXPECT_EQ(s.rows_committed(), total_rows());
  EXPECT_EQ(s.samples_fed(), static_cast<int64_t>(raw_.size()));
  EXPECT_EQ(s.conv_rows(), offline_.conv_features.size(2));
  EXPECT_GE(s.rows_available(), total_rows());
  for (float v : std::vector<float>(rows.data_ptr<float>(), rows.data_ptr<float>() + rows.numel()))
    ASSERT_TRUE(std::isfinite(v));
}

TEST(Wav2Vec2Stream, RefusesAModelInTrainingMode) {
  Wav2Vec2Config c;
  c.conv_dim = std::vector<int64_t>(7, 8);
  c.hidden_size = 16;
  c.num_hidden_layers = 1;
  c.num_attention_heads = 2;
  c.intermediate_size = 32;
  Wav2Vec2Model m(c);
  m->train();
  EXPECT_THROW(Wav2Vec2Stream(m, {}), Error);
}

INSTANTIATE_TEST_SUITE_P(Golden, Wav2Vec2StreamGolden, ::testing::ValuesIn(test::kGoldenCases), test::golden_case_name);

}  // namespace
