// Streaming inference on the golden clip and checkpoints (../shared/golden).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "codetalker/infer/engine.h"
#include "codetalker/io/error.h"
#include "codetalker/infer/stream.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage2.h"
#include "test_support.h"

using namespace codetalker;

namespace {

struct StreamCase {
  const char* dataset;
  const char* stage1;
  const char* stage2;
};

// How gtest prints a case (instead of its bytes).
void PrintTo(const StreamCase& c, std::ostream* os) { *os << c.dataset; }

class EngineStream : public ::testing::TestWithParam<StreamCase> {
 protected:
  void SetUp() override {
    const auto& c = GetParam();
    const std::string dir = test::shared_path(std::string("golden/golden-tiny-100/") + c.dataset);
    const std::string ck = test::shared_path("golden/ckpt-tiny-100");
    if (dir.empty() || ck.empty()) CT_SHARED_ABSENT << "shared/golden absent";
    cfg_ = io::Config::load(ck + "/config/" + c.dataset + "/stage2.yaml");
    register_extra_keys(cfg_);
    model_ = load_codetalker(cfg_, {ck + "/" + c.stage2, ck + "/" + c.stage1, ck + "/facebook/wav2vec2-base-960h"});
    model_->eval();
    std::ifstream mf(dir + "/manifest.json");
    auto manifest = nlohmann::json::parse(mf);
    style_ = {condition_index(cfg_, manifest["condition"].get<std::string>()), std::nullopt, 1.0};
    auto raw = to_tensor(io::read_npy(dir + "/input/audio_raw.npy")).reshape({-1}).contiguous();
    raw_.assign(raw.data_ptr<float>(), raw.data_ptr<float>() + raw.numel());
    input_ = to_tensor(io::read_npy(dir + "/input/audio_input.npy")).reshape({1, -1});
    auto t = to_tensor(io::read_npy(dir + "/input/template.npy")).reshape({-1}).contiguous();
    tmpl_.assign(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
  }
  io::Config cfg_;
  CodeTalker model_{nullptr};
  Style style_;
  std::vector<float> raw_, tmpl_;
  torch::Tensor input_;
};

// Both encoders (incremental: everything is encoded in finish(), with the clip's statistics).
TEST_P(EngineStream, UnboundedContextReproducesTheOfflineEngine) {
  torch::NoGradGuard ng;
  const int64_t W = 8;
  for (auto enc : {infer::StreamEncoder::Incremental, infer::StreamEncoder::Window})
  for (infer::Mode mode : {infer::Mode::Window, infer::Mode::Cached}) {
    SCOPED_TRACE(std::string(infer::mode_name(mode)) + " " + infer::stream_encoder_name(enc));
    PredictTrace trace;
    infer::predict(model_, input_, torch::tensor(tmpl_).unsqueeze(0), style_, {mode, W}, &trace);
    infer::Streamer st(model_, tmpl_, style_, {W, 0.1, 1000.0, 1000.0, mode, enc});
    std::vector<float> frames;
    for (size_t i = 0; i < raw_.size(); i += 1000) {
      auto f = st.push(raw_.data() + i, std::min<size_t>(1000, raw_.size() - i));
      EXPECT_TRUE(f.empty()) << "a look-ahead beyond the clip emits nothing before finish()";
    }
    frames = st.finish();
    const int64_t V = static_cast<int64_t>(tmpl_.size());
    const int64_t T = trace.step_frames.size(0);
    ASSERT_EQ(static_cast<int64_t>(frames.size()), T * V);
    auto got = torch::from_blob(frames.data(), {T, V}).clone() - torch::tensor(tmpl_).unsqueeze(0);
    const double scale = trace.step_frames.abs().max().item<double>();
    EXPECT_LE((got - trace.step_frames).abs().max().item<double>(), 1e-4 * scale);
  }
}

TEST_P(EngineStream, EmitsFramesWithinTheStatedLatency) {
  torch::NoGradGuard ng;
  infer::StreamOptions so;  // the dataset's default chunk and look-ahead
  so.window = 8;
  infer::Streamer st(model_, tmpl_, style_, so);
  EXPECT_LE(st.latency_s(), 0.3);
  const bool biwi = std::string(GetParam().dataset) == "BIWI";
  EXPECT_NEAR(st.chunk_s(), biwi ? 0.2 : 0.1, 1e-9);
  EXPECT_NEAR(st.lookahead_s(), biwi ? 0.08 : 0.1, 1e-9);
  const int64_t V = static_cast<int64_t>(tmpl_.size());
  int64_t total = 0, before_finish = 0;
  const size_t piece = 320;
  for (size_t i = 0; i < raw_.size(); i += piece) {
    const size_t n = std::min(piece, raw_.size() - i);
    auto f = st.push(raw_.data() + i, n);
    ASSERT_EQ(f.size() % V, 0u);
    total += static_cast<int64_t>(f.size()) / V;
    const int64_t received = static_cast<int64_t>(i + n);
    // Every frame out so far had its audio (plus look-ahead) in; every frame whose audio is
    // in has come out.
    if (total > 0) {
      EXPECT_LE(st.samples_needed_for(total - 1), received);
    }
    EXPECT_GT(st.samples_needed_for(total), received);
    for (float v : f) ASSERT_TRUE(std::isfinite(v));
  }
  before_finish = total;
  auto rest = st.finish();
  total += static_cast<int64_t>(rest.size()) / V;
  EXPECT_EQ(total, model_->frames_for_samples(static_cast<int64_t>(raw_.size())));
  EXPECT_GT(before_finish, 0);
  EXPECT_EQ(st.frames_emitted(), total);
  EXPECT_THROW(st.push(raw_.data(), 10), Error);
}

// The frames do not depend on how the audio is cut into pushes (both encoders; the defaults).
TEST_P(EngineStream, FramesDoNotDependOnThePushSizes) {
  torch::NoGradGuard ng;
  for (auto enc : {infer::StreamEncoder::Incremental, infer::StreamEncoder::Window}) {
    SCOPED_TRACE(infer::stream_encoder_name(enc));
    infer::StreamOptions so;
    so.window = 8;
    so.encoder = enc;
    auto run = [&](size_t piece) {
      infer::Streamer st(model_, tmpl_, style_, so);
      std::vector<float> frames;
      for (size_t i = 0; i < raw_.size(); i += piece) {
        auto f = st.push(raw_.data() + i, std::min(piece, raw_.size() - i));
        frames.insert(frames.end(), f.begin(), f.end());
      }
      auto f = st.finish();
      frames.insert(frames.end(), f.begin(), f.end());
      return frames;
    };
    const auto ref = run(320);
    EXPECT_EQ(static_cast<int64_t>(ref.size()),
              model_->frames_for_samples(static_cast<int64_t>(raw_.size())) * static_cast<int64_t>(tmpl_.size()));
    EXPECT_EQ(run(17), ref);
    EXPECT_EQ(run(1601), ref);
    EXPECT_EQ(run(raw_.size()), ref);
  }
}

INSTANTIATE_TEST_SUITE_P(Golden, EngineStream,
                         ::testing::Values(StreamCase{"vocaset", "vocaset/vocaset_stage1.pth.tar", "vocaset/vocaset_stage2.pth.tar"},
                                           StreamCase{"BIWI", "BIWI/biwi_stage1.pth.tar", "BIWI/biwi_stage2.pth.tar"}),
                         [](const ::testing::TestParamInfo<StreamCase>& p) { return std::string(p.param.dataset); });

}  // namespace
