// The cached engine mode's matrix-vector kernels (half precision; int8 with a scale per row)
// against float32 products of the same rounded weights, on every shape path (4-row blocks, row
// and column remainders, products below the two-thread split), and the two-thread split
// against one thread.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <thread>

#include "codetalker/runtime.h"
#include "infer/gemv.h"

using namespace codetalker;

namespace {

const std::vector<std::pair<int64_t, int64_t>> kShapes = {{3072, 1024}, {1024, 5120}, {37, 100}, {66, 17}, {5, 8}, {1, 3}};

struct Int8Matrix {
  torch::Tensor q, scale;
};

Int8Matrix quantize(const torch::Tensor& w) {
  Int8Matrix m{torch::empty(w.sizes(), torch::kChar), torch::empty({w.size(0)})};
  infer::quantize_rows_int8(w.data_ptr<float>(), w.size(0), w.size(1), m.q.data_ptr<int8_t>(), m.scale.data_ptr<float>());
  return m;
}

torch::Tensor int8_product(const Int8Matrix& m, const torch::Tensor& x, const float* bias) {
  auto y = torch::empty({m.q.size(0)});
  infer::int8_gemv(m.q.data_ptr<int8_t>(), m.scale.data_ptr<float>(), x.data_ptr<float>(), bias, y.data_ptr<float>(),
                   m.q.size(0), m.q.size(1));
  return y;
}

torch::Tensor half_product(const torch::Tensor& half, const torch::Tensor& x, const float* bias) {
  auto y = torch::empty({half.size(0)});
  infer::half_gemv(reinterpret_cast<const uint16_t*>(half.data_ptr<at::Half>()), x.data_ptr<float>(), bias,
                   y.data_ptr<float>(), half.size(0), half.size(1));
  return y;
}

// Sets the process's compute threads for a scope (the two-thread split follows them).
class Threads {
 public:
  explicit Threads(int n) : before_(compute_threads()) { configure_runtime(n); }
  ~Threads() { configure_runtime(before_); }

 private:
  int before_;
};

}  // namespace

TEST(Gemv, HalfMatchesAFloatProductOfTheRoundedWeights) {
  if (!infer::gemv_kernels_available()) GTEST_SKIP() << "no AVX-512F or AVX2+F16C on this CPU: the scalar path runs";
  torch::manual_seed(2);
  for (auto [rows, cols] : kShapes) {
    auto w = torch::randn({rows, cols}) * 0.05;
    auto half = w.to(torch::kHalf).contiguous();
    auto x = torch::randn({cols});
    auto b = torch::randn({rows});
    auto want = torch::mv(half.to(torch::kFloat), x) + b;
    auto got = half_product(half, x, b.data_ptr<float>());
    const double scale = want.abs().max().item<double>();
    EXPECT_LE((got - want).abs().max().item<double>(), 1e-5 * scale * std::sqrt(double(cols))) << rows << "x" << cols;
    auto nobias = half_product(half, x, nullptr);
    EXPECT_LE((nobias + b - got).abs().max().item<double>(), 1e-5 * scale) << rows << "x" << cols;
  }
}

TEST(Gemv, Int8RowsAreWithinHalfAStepOfTheWeights) {
  torch::manual_seed(3);
  auto w = torch::randn({9, 300}) * 0.07;
  w[4].zero_();                 // an all-zero row: scale 1, every q 0
  w[6][17] = 5.0;               // one large weight sets its row's step
  auto m = quantize(w);
  const auto s = m.scale;
  EXPECT_EQ(s[4].item<float>(), 1.0f);
  EXPECT_EQ(m.q[4].abs().sum().item<int64_t>(), 0);
  for (int64_t r = 0; r < w.size(0); ++r) {
    if (r != 4) {
      EXPECT_FLOAT_EQ(s[r].item<float>(), w[r].abs().max().item<float>() / 127.0f) << r;
    }
    EXPECT_EQ(m.q[r].abs().max().item<int64_t>(), r == 4 ? 0 : 127) << r;  // the largest weight maps to ±127
    auto err = (m.q[r].to(torch::kFloat) * s[r] - w[r]).abs().max().item<double>();
    EXPECT_LE(err, 0.5 * s[r].item<double>() * (1 + 1e-6)) << r;
  }
}

TEST(Gemv, Int8MatchesAFloatProductOfTheDequantisedWeights) {
  torch::manual_seed(4);
  for (auto [rows, cols] : kShapes) {
    auto w = torch::randn({rows, cols}) * 0.05;
    auto m = quantize(w);
    auto deq = m.q.to(torch::kFloat) * m.scale.unsqueeze(1);
    auto x = torch::randn({cols});
    auto b = torch::randn({rows});
    auto want = torch::mv(deq, x) + b;
    auto got = int8_product(m, x, b.data_ptr<float>());
    const double scale = want.abs().max().item<double>();
    EXPECT_LE((got - want).abs().max().item<double>(), 1e-5 * scale * std::sqrt(double(cols))) << rows << "x" << cols;
    // And the quantisation's own error against the float weights stays at the ~1% its step implies.
    auto exact = torch::mv(w, x) + b;
    EXPECT_LE((got - exact).norm().item<double>(), 0.02 * (exact - b).norm().item<double>()) << rows << "x" << cols;
  }
}

TEST(Gemv, TwoThreadsComputeEveryRowAsOneThreadDoes) {
  torch::manual_seed(5);
  // 3072 x 1024 and 1024 x 5120 are split (≥ kGemvSplitWeights); rows land in chunks of a
  // multiple of 4, so each row runs the same kernel path as on one thread: bit-identical.
  for (auto [rows, cols] : {std::pair<int64_t, int64_t>{3072, 1024}, {1024, 5120}, {1030, 300}}) {
    ASSERT_GE(rows * cols, infer::kGemvSplitWeights);
    auto w = torch::randn({rows, cols}) * 0.05;
    auto half = w.to(torch::kHalf).contiguous();
    auto m = quantize(w);
    auto x = torch::randn({cols});
    torch::Tensor h1, q1, h2, q2;
    {
      Threads one(1);
      h1 = half_product(half, x, nullptr);
      q1 = int8_product(m, x, nullptr);
    }
    {
      Threads two(2);
      for (int rep = 0; rep < 50; ++rep) {  // many jobs in a row: the helper spinning, claiming, sleeping
        h2 = half_product(half, x, nullptr);
        q2 = int8_product(m, x, nullptr);
        ASSERT_TRUE(torch::equal(h1, h2)) << rows << "x" << cols << " rep " << rep;
        ASSERT_TRUE(torch::equal(q1, q2)) << rows << "x" << cols << " rep " << rep;
        if (rep == 25) std::this_thread::sleep_for(std::chrono::milliseconds(2));  // past the helper's spin: it sleeps
      }
    }
  }
}

TEST(Gemv, ConcurrentCallersEachGetTheirOwnProduct) {
  // A server's sessions on several threads: one holds the helper, the others run alone.
  torch::manual_seed(6);
  Threads two(2);
  auto w = torch::randn({2048, 512}) * 0.05;
  auto half = w.to(torch::kHalf).contiguous();
  std::vector<torch::Tensor> xs, want, got(4);
  for (int t = 0; t < 4; ++t) {
    xs.push_back(torch::randn({512}));
    want.push_back(torch::mv(half.to(torch::kFloat), xs.back()));
  }
  std::vector<std::thread> threads;
  std::atomic<int> bad{0};
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int rep = 0; rep < 40; ++rep) {
        auto y = half_product(half, xs[t], nullptr);
        if ((y - want[t]).abs().max().item<double>() > 1e-3) ++bad;
      }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(bad.load(), 0);
}

TEST(Gemv, FloatRowsAndWeightedRowSumsMatchTorch) {
  torch::manual_seed(5);
  for (auto [rows, cols] : kShapes) {
    auto w = torch::randn({rows, cols}) * 0.05;
    auto x = torch::randn({cols});
    auto b = torch::randn({rows});
    auto y = torch::empty({rows});
    infer::float_gemv(w.data_ptr<float>(), x.data_ptr<float>(), b.data_ptr<float>(), y.data_ptr<float>(), rows, cols);
    auto want = torch::addmv(b, w, x);
    EXPECT_LE((y - want).abs().max().item<float>(), 1e-5f * (1 + want.abs().max().item<float>())) << rows << "x" << cols;
    // Σ_j p[j]·w[j][·]: the transposed product.
    auto p = torch::rand({rows});
    auto s = torch::empty({cols});
    infer::weighted_row_sum(w.data_ptr<float>(), p.data_ptr<float>(), rows, cols, s.data_ptr<float>());
    auto want_s = torch::mv(w.t(), p);
    EXPECT_LE((s - want_s).abs().max().item<float>(), 1e-5f * (1 + want_s.abs().max().item<float>())) << rows << "x" << cols;
  }
}

// The engine's one-row attention over cached keys/values (a window of a larger buffer, as the
// caches hold them) against torch's softmax attention, with and without a bias, on the
// one-thread and the split-over-heads paths, and the split against one thread bit for bit.
TEST(Gemv, OneRowAttentionMatchesTorchOnBothThreadPaths) {
  torch::manual_seed(6);
  struct Case {
    int64_t heads, n, hd, cap, first;
  };
  for (const Case& c : {Case{4, 600, 256, 700, 100}, Case{8, 33, 128, 64, 31}, Case{3, 1, 5, 4, 2}, Case{4, 17, 19, 17, 0}}) {
    auto kbuf = torch::randn({c.heads, c.cap, c.hd}), vbuf = torch::randn({c.heads, c.cap, c.hd});
    auto k = kbuf.narrow(1, c.first, c.n), v = vbuf.narrow(1, c.first, c.n);
    auto q = torch::randn({c.heads, 1, c.hd}) * 0.1;
    auto bias = torch::randn({c.heads, 1, c.n});
    for (bool with_bias : {false, true}) {
      auto att = torch::matmul(q, k.transpose(1, 2));
      if (with_bias) att = att + bias;
      auto want = torch::matmul(torch::softmax(att, -1), v);
      torch::Tensor got[2];
      for (int threads : {1, 2}) {
        Threads t(threads);
        got[threads - 1] = torch::empty({c.heads, 1, c.hd});
        infer::attend_one_row(q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), k.stride(0),
                              with_bias ? bias.data_ptr<float>() : nullptr, got[threads - 1].data_ptr<float>(), c.heads,
                              c.n, c.hd);
        EXPECT_LE((got[threads - 1] - want).abs().max().item<float>(), 1e-5f)
            << c.heads << "x" << c.n << "x" << c.hd << " bias " << with_bias << " threads " << threads;
      }
      EXPECT_TRUE(torch::equal(got[0], got[1])) << c.heads << "x" << c.n << "x" << c.hd;
    }
  }
}

// The packed product (exact mode's stage-I re-decode) against torch's, on every tile path
// (8-row tiles and remainders, one and several k passes, a product below the split), from a
// panel inside the packed matrix (the kv columns of a qkv weight), with and without a bias,
// into rows wider than the product; two threads give exactly one thread's result.
TEST(Gemv, PackedProductsMatchTorchOnEveryTilePathAndBothThreadPaths) {
  if (!infer::packed_gemm_available()) GTEST_SKIP() << "this CPU has no AVX-512F";
  torch::manual_seed(7);
  struct Case {
    int64_t m, n, k;
  };
  for (const Case& c : {Case{240, 3072, 1024}, Case{13, 1024, 1536}, Case{8, 64, 700}, Case{3, 96, 1100}, Case{1, 32, 5}}) {
    auto w = torch::randn({c.n, c.k});
    auto packed = torch::empty({c.n * c.k});
    infer::pack_weights(w.data_ptr<float>(), c.n, c.k, packed.data_ptr<float>());
    auto abuf = torch::randn({c.m, c.k + 3});
    auto a = abuf.narrow(1, 1, c.k);  // row stride k + 3
    auto bias = torch::randn({c.n});
    const int64_t col0 = c.n > 32 ? 32 : 0, n = c.n - col0;  // from the second panel on
    for (bool with_bias : {false, true}) {
      auto wn = w.narrow(0, col0, n);
      auto want = with_bias ? torch::addmm(bias.narrow(0, col0, n), a, wn.t()) : torch::mm(a, wn.t());
      torch::Tensor got[2];
      for (int threads : {1, 2}) {
        Threads t(threads);
        auto out = torch::full({c.m, n + 5}, 7.0f);
        infer::packed_gemm(a.data_ptr<float>(), a.stride(0), packed.data_ptr<float>() + col0 * c.k, n, c.k,
                           with_bias ? bias.data_ptr<float>() + col0 : nullptr, out.data_ptr<float>(), out.stride(0),
                           c.m);
        got[threads - 1] = out.narrow(1, 0, n);
        EXPECT_TRUE(torch::equal(out.narrow(1, n, 5), torch::full({c.m, 5}, 7.0f))) << "wrote past the product's columns";
        const float tol = 2e-6f * std::sqrt(float(c.k)) * want.abs().max().item<float>();
        EXPECT_LE((got[threads - 1] - want).abs().max().item<float>(), tol)
            << c.m << "x" << n << "x" << c.k << " bias " << with_bias << " threads " << threads;
      }
      EXPECT_TRUE(torch::equal(got[0], got[1])) << c.m << "x" << n << "x" << c.k;
    }
  }
}

// Many-row attention through the packed kernel (exact mode's stage-I attention) against torch's
// softmax(scale·Q·Kᵀ)·V (queries: the last m of n rows), heads interleaved in wider rows, key
// counts off and on the panel width.
TEST(Gemv, ManyRowAttentionMatchesTorchOnBothThreadPaths) {
  if (!infer::packed_gemm_available()) GTEST_SKIP() << "this CPU has no AVX-512F";
  torch::manual_seed(8);
  struct Case {
    int64_t heads, m, n, hd;
  };
  for (const Case& c : {Case{8, 240, 240, 128}, Case{8, 1, 77, 128}, Case{2, 9, 32, 64}, Case{3, 5, 6, 32}, Case{3, 1, 1, 32}}) {
    const int64_t D = c.heads * c.hd;
    auto qkv = torch::randn({c.n, 3 * D + 7});  // q, k, v side by side, row stride 3D + 7
    auto q = qkv.narrow(0, c.n - c.m, c.m).narrow(1, 0, D), k = qkv.narrow(1, D, D), v = qkv.narrow(1, 2 * D, D);
    const float scale = 1.0f / std::sqrt(float(c.hd));
    auto qh = q.reshape({c.m, c.heads, c.hd}).transpose(0, 1), kh = k.reshape({c.n, c.heads, c.hd}).transpose(0, 1),
         vh = v.reshape({c.n, c.heads, c.hd}).transpose(0, 1);
    auto want = torch::matmul(torch::softmax(torch::matmul(qh, kh.transpose(1, 2)) * scale, -1), vh)
                    .transpose(0, 1)
                    .reshape({c.m, D});
    torch::Tensor got[2];
    for (int threads : {1, 2}) {
      Threads t(threads);
      got[threads - 1] = torch::empty({c.m, D});
      infer::attend_rows(q.data_ptr<float>(), qkv.stride(0), k.data_ptr<float>(), qkv.stride(0), v.data_ptr<float>(),
                         qkv.stride(0), got[threads - 1].data_ptr<float>(), D, c.heads, c.m, c.n, c.hd, scale);
      EXPECT_LE((got[threads - 1] - want).abs().max().item<float>(), 2e-5f)
          << c.heads << "x" << c.m << "x" << c.n << "x" << c.hd << " threads " << threads;
    }
    EXPECT_TRUE(torch::equal(got[0], got[1]));
  }
}
