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

// The rows of issue 6's window encoder (infer::Streamer's StreamEncoder::Window): every block
// re-encoded with `ctx` units of past and `la` of future audio, normalised with the statistics
// of the audio up to the end of the call.
torch::Tensor window_encoded(Wav2Vec2Model& m, AudioMode mode, const std::vector<float>& raw, int64_t total, int64_t ctx,
                             int64_t la) {
  torch::NoGradGuard ng;
  const bool biwi = mode == AudioMode::BIWI;
  const int64_t unit = biwi ? 640 : 1600, rows = biwi ? 2 : 3, frames = biwi ? 1 : 3, tail = 80;
  const auto n = static_cast<int64_t>(raw.size());
  std::vector<torch::Tensor> parts;
  int64_t done = 0;
  for (int64_t u = 0; done < total; ++u) {
    const int64_t c = std::min(ctx, u), a0 = (u - c) * unit;
    const bool last = (u + 1 + la) * unit + tail > n;
    const int64_t a1 = last ? n : (u + 1 + la) * unit + tail;
    std::vector<float> piece(raw.begin(), raw.begin() + a1);
    auto norm = io::normalize_speech(piece);
    auto a = torch::tensor(std::vector<float>(norm.begin() + a0, norm.end())).unsqueeze(0);
    const int64_t frame_num = last ? 0 : (c + 1 + la) * frames;
    auto h = m->forward(a, mode, frame_num).last_hidden_state[0];
    const int64_t r0 = c * rows, r1 = last ? h.size(0) : r0 + rows;
    auto keep = h.slice(0, r0, std::min(r1, r0 + total - done));
    parts.push_back(keep);
    done += keep.size(0);
    if (last) break;
  }
  return torch::cat(parts, 0);
}

// Streamed as infer::Streamer does at its defaults (0.1 s blocks; look-ahead 0.1 s VOCASET,
// 0.16 s BIWI), with a context longer than the clip and with 1 s: the rows' deviation from the
// offline encoder (relative mean |difference|) stays within that of the window encoder it
// replaces (printed with the parts: GroupNorm statistics, look-ahead).
TEST_P(Wav2Vec2StreamGolden, StreamedRowsStayAsNearTheOfflineEncoderAsTheWindowEncoder) {
  const bool biwi = mode_ == AudioMode::BIWI;
  const int64_t chunk = biwi ? 2 : 1, la = biwi ? 4 : 1, ctx = biwi ? 25 : 10;  // units (ctx: 1 s)
  auto ref = offline_.last_hidden_state[0];
  auto rel = [&](const torch::Tensor& rows) {
    EXPECT_EQ(rows.sizes(), ref.sizes());
    return (rows - ref).abs().mean().item<double>() / ref.abs().mean().item<double>();
  };
  Wav2Vec2Stream unbounded(model_, options());
  const double d_inc = rel(streamed(unbounded, chunk, la));
  Wav2Vec2Stream bounded(model_, options(ctx * (biwi ? 2 : 3)));
  const double d_inc_1s = rel(streamed(bounded, chunk, la));
  Wav2Vec2Stream far(model_, options());
  const double d_far = rel(streamed(far, chunk, la + 5));
  const double d_win = rel(window_encoded(model_, mode_, raw_, total_rows(), ctx, la));
  // By thirds of the clip: VOCASET's interpolation ratio (5/3 against the clip's stretched
  // (T50 − 1)/(T − 1)) moves the rows apart linearly along the clip.
  Wav2Vec2Stream again(model_, options());
  auto inc = streamed(again, chunk, la), win = window_encoded(model_, mode_, raw_, total_rows(), ctx, la);
  const int64_t T = ref.size(0);
  auto third = [&](const torch::Tensor& rows, int64_t k) {
    auto a = rows.slice(0, k * T / 3, (k + 1) * T / 3), b = ref.slice(0, k * T / 3, (k + 1) * T / 3);
    return (a - b).abs().mean().item<double>() / b.abs().mean().item<double>();
  };
  std::printf("rows vs offline (mean |diff| / mean |row|): incremental %.3e (1 s context %.3e, look-ahead +5 units "
              "%.3e; thirds %.3f %.3f %.3f), window encoder %.3e (thirds %.3f %.3f %.3f)\n",
              d_inc, d_inc_1s, d_far, third(inc, 0), third(inc, 1), third(inc, 2), d_win, third(win, 0), third(win, 1),
              third(win, 2));
  if (biwi) {
    EXPECT_LE(d_inc_1s, 1.1 * d_win);
    EXPECT_LE(d_inc, 1.1 * d_win);
  } else {
    EXPECT_LE(d_inc_1s, 0.75);  // measured 0.65-0.66 on both VOCASET golden clips (docs/INFERENCE.md)
    EXPECT_LE(third(inc, 0), 1.1 * third(win, 0) + 0.05);
  }
  EXPECT_LT(d_far, d_inc);  // more look-ahead, closer to offline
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
