// The cached engine mode's half-precision matrix-vector kernel against a float32
// product of the same (half-rounded) weights: every shape path (4-row blocks, row
// and column remainders, the one-thread split below 64 rows).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "infer/half_gemv.h"

using namespace codetalker;

TEST(HalfGemv, MatchesAFloatProductOfTheRoundedWeights) {
  if (!infer::half_gemv_available()) GTEST_SKIP() << "no AVX-512F or AVX2+F16C on this CPU: the scalar path runs";
  torch::manual_seed(2);
  for (auto [rows, cols] : {std::pair<int64_t, int64_t>{3072, 1024}, {1024, 5120}, {37, 100}, {66, 17}, {5, 8}, {1, 3}}) {
    auto w = torch::randn({rows, cols}) * 0.05;
    auto half = w.to(torch::kHalf).contiguous();
    auto x = torch::randn({cols});
    auto b = torch::randn({rows});
    auto want = torch::mv(half.to(torch::kFloat), x) + b;
    auto got = torch::empty({rows});
    infer::half_gemv(reinterpret_cast<const uint16_t*>(half.data_ptr<at::Half>()), x.data_ptr<float>(),
                     b.data_ptr<float>(), got.data_ptr<float>(), rows, cols);
    const double scale = want.abs().max().item<double>();
    EXPECT_LE((got - want).abs().max().item<double>(), 1e-5 * scale * std::sqrt(double(cols))) << rows << "x" << cols;
    auto nobias = torch::empty({rows});
    infer::half_gemv(reinterpret_cast<const uint16_t*>(half.data_ptr<at::Half>()), x.data_ptr<float>(), nullptr,
                     nobias.data_ptr<float>(), rows, cols);
    EXPECT_LE((nobias + b - got).abs().max().item<double>(), 1e-5 * scale) << rows << "x" << cols;
  }
}
