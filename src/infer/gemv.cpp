#include "gemv.h"

#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <limits>
#include <vector>
#include <mutex>
#include <thread>

#include "codetalker/runtime.h"

namespace codetalker::infer {

namespace {

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000) << 16, exp = (h >> 10) & 0x1f, man = h & 0x3ff;
  uint32_t bits;
  if (exp == 0) {
    if (man == 0) {
      bits = sign;
    } else {  // subnormal: normalise
      int e = -1;
      uint32_t m = man;
      do {
        ++e;
        m <<= 1;
      } while (!(m & 0x400));
      bits = sign | uint32_t(127 - 15 - e) << 23 | (m & 0x3ff) << 13;
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | man << 13;
  } else {
    bits = sign | (exp + 127 - 15) << 23 | man << 13;
  }
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

// One kernel per instruction set for both storage types: T = uint16_t (half precision) or
// int8_t; a row's sum is multiplied by scale[r] when scale is given (int8).
inline float to_float(uint16_t h) { return half_to_float(h); }
inline float to_float(int8_t q) { return static_cast<float>(q); }
inline float to_float(float f) { return f; }

template <typename T>
void rows_scalar(const T* w, const float* scale, const float* x, float* y, int64_t r0, int64_t r1, int64_t cols) {
  for (int64_t r = r0; r < r1; ++r) {
    float acc = 0;
    for (int64_t c = 0; c < cols; ++c) acc += to_float(w[r * cols + c]) * x[c];
    y[r] = scale ? acc * scale[r] : acc;
  }
}

// 16 weights → floats (maskz forms: GCC 12 warns on the plain ones' undefined sources).
__attribute__((target("avx512f"))) inline __m512 load16(const uint16_t* p) {
  return _mm512_maskz_cvtph_ps(0xFFFF, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
}
__attribute__((target("avx512f"))) inline __m512 load16(const int8_t* p) {
  const __m512i i = _mm512_maskz_cvtepi8_epi32(0xFFFF, _mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
  return _mm512_maskz_cvtepi32_ps(0xFFFF, i);
}

__attribute__((target("avx512f"))) inline __m512 load16(const float* p) { return _mm512_loadu_ps(p); }

__attribute__((target("avx512f"))) inline float sum16(__m512 v) {
  alignas(64) float t[16];
  _mm512_store_ps(t, v);
  float s = 0;
  for (float x : t) s += x;
  return s;
}

template <typename T>
__attribute__((target("avx512f"))) void rows_avx512(const T* w, const float* scale, const float* x, float* y,
                                                     int64_t r0, int64_t r1, int64_t cols) {
  const int64_t body = cols & ~int64_t(15);
  int64_t r = r0;
  // Four rows at a time share each load of x. Each 64 bytes of progress prefetch the same
  // offsets of the next four rows: the hardware prefetcher alone reached ~55% of the read
  // bandwidth on four interleaved 2 KB streams (measured, 3072×1024 halves out of cache:
  // 16.3 → 22.6 GB/s on one thread, 31.9 → 43.8 GB/s on two; two blocks ahead was slower).
  constexpr int64_t kLine = 64 / sizeof(T);  // columns per cache line
  for (; r + 4 <= r1; r += 4) {
    const T* w0 = w + r * cols;
    const T* next = r + 8 <= r1 ? w0 + 4 * cols : nullptr;
    __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
    for (int64_t c = 0; c < body; c += 16) {
      if (next && c % kLine == 0)
        for (int k = 0; k < 4; ++k) _mm_prefetch(reinterpret_cast<const char*>(next + k * cols + c), _MM_HINT_T0);
      const __m512 xv = _mm512_loadu_ps(x + c);
      a0 = _mm512_fmadd_ps(load16(w0 + c), xv, a0);
      a1 = _mm512_fmadd_ps(load16(w0 + cols + c), xv, a1);
      a2 = _mm512_fmadd_ps(load16(w0 + 2 * cols + c), xv, a2);
      a3 = _mm512_fmadd_ps(load16(w0 + 3 * cols + c), xv, a3);
    }
    float s[4] = {sum16(a0), sum16(a1), sum16(a2), sum16(a3)};
    for (int64_t c = body; c < cols; ++c)
      for (int k = 0; k < 4; ++k) s[k] += to_float(w0[k * cols + c]) * x[c];
    for (int k = 0; k < 4; ++k) y[r + k] = scale ? s[k] * scale[r + k] : s[k];
  }
  for (; r < r1; ++r) {
    const T* wr = w + r * cols;
    __m512 a = _mm512_setzero_ps();
    for (int64_t c = 0; c < body; c += 16) a = _mm512_fmadd_ps(load16(wr + c), _mm512_loadu_ps(x + c), a);
    float s = sum16(a);
    for (int64_t c = body; c < cols; ++c) s += to_float(wr[c]) * x[c];
    y[r] = scale ? s * scale[r] : s;
  }
}

// 8 weights → floats.
__attribute__((target("avx2,fma,f16c"))) inline __m256 load8(const uint16_t* p) {
  return _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
}
__attribute__((target("avx2,fma,f16c"))) inline __m256 load8(const int8_t* p) {
  return _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))));
}

__attribute__((target("avx2,fma,f16c"))) inline __m256 load8(const float* p) { return _mm256_loadu_ps(p); }

__attribute__((target("avx2,fma,f16c"))) float sum8(__m256 v) {
  alignas(32) float t[8];
  _mm256_store_ps(t, v);
  return ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]));
}

template <typename T>
__attribute__((target("avx2,fma,f16c"))) void rows_avx2(const T* w, const float* scale, const float* x, float* y,
                                                         int64_t r0, int64_t r1, int64_t cols) {
  const int64_t body = cols & ~int64_t(7);
  for (int64_t r = r0; r < r1; ++r) {
    const T* wr = w + r * cols;
    __m256 a0 = _mm256_setzero_ps(), a1 = a0;
    int64_t c = 0;
    for (; c + 16 <= body; c += 16) {
      a0 = _mm256_fmadd_ps(load8(wr + c), _mm256_loadu_ps(x + c), a0);
      a1 = _mm256_fmadd_ps(load8(wr + c + 8), _mm256_loadu_ps(x + c + 8), a1);
    }
    for (; c < body; c += 8) a0 = _mm256_fmadd_ps(load8(wr + c), _mm256_loadu_ps(x + c), a0);
    float s = sum8(_mm256_add_ps(a0, a1));
    for (; c < cols; ++c) s += to_float(wr[c]) * x[c];
    y[r] = scale ? s * scale[r] : s;
  }
}

template <typename T>
using RowsFn = void (*)(const T*, const float*, const float*, float*, int64_t, int64_t, int64_t);

template <typename T>
RowsFn<T> pick() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f")) return rows_avx512<T>;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("f16c"))
    return rows_avx2<T>;
  return nullptr;
}

const RowsFn<uint16_t> kHalfRows = pick<uint16_t>();
const RowsFn<int8_t> kInt8Rows = pick<int8_t>();
const RowsFn<float> kFloatRows = pick<float>();

// out[0, cols) = Σ_j p[j] · v[j·cols + ·] (rows j in [0, n)).
using WeightedSumFn = void (*)(const float* v, const float* p, int64_t n, int64_t cols, float* out);

void weighted_sum_scalar(const float* v, const float* p, int64_t n, int64_t cols, float* out) {
  std::fill(out, out + cols, 0.0f);
  for (int64_t j = 0; j < n; ++j)
    for (int64_t c = 0; c < cols; ++c) out[c] += p[j] * v[j * cols + c];
}

__attribute__((target("avx512f"))) void weighted_sum_avx512(const float* v, const float* p, int64_t n, int64_t cols,
                                                             float* out) {
  const int64_t body = cols & ~int64_t(15);
  std::fill(out, out + cols, 0.0f);
  for (int64_t j = 0; j < n; ++j) {
    const float* vj = v + j * cols;
    const __m512 pj = _mm512_set1_ps(p[j]);
    for (int64_t c = 0; c < body; c += 16)
      _mm512_storeu_ps(out + c, _mm512_fmadd_ps(pj, _mm512_loadu_ps(vj + c), _mm512_loadu_ps(out + c)));
    for (int64_t c = body; c < cols; ++c) out[c] += p[j] * vj[c];
  }
}

__attribute__((target("avx2,fma"))) void weighted_sum_avx2(const float* v, const float* p, int64_t n, int64_t cols,
                                                            float* out) {
  const int64_t body = cols & ~int64_t(7);
  std::fill(out, out + cols, 0.0f);
  for (int64_t j = 0; j < n; ++j) {
    const float* vj = v + j * cols;
    const __m256 pj = _mm256_set1_ps(p[j]);
    for (int64_t c = 0; c < body; c += 8)
      _mm256_storeu_ps(out + c, _mm256_fmadd_ps(pj, _mm256_loadu_ps(vj + c), _mm256_loadu_ps(out + c)));
    for (int64_t c = body; c < cols; ++c) out[c] += p[j] * vj[c];
  }
}

WeightedSumFn pick_weighted_sum() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f")) return weighted_sum_avx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return weighted_sum_avx2;
  return weighted_sum_scalar;
}
const WeightedSumFn kWeightedSum = pick_weighted_sum();

// ---- two threads over the rows of one product

// The calling thread and one helper thread claim chunks of rows from a shared counter; the
// caller never waits for the helper to *start* (a helper that is not running, e.g. on a machine
// busy with other work, simply claims nothing and the caller does every chunk), only for the
// chunks the helper has claimed to finish. (An OpenMP region's closing barrier waits for every
// thread of the team: on a 2-core machine with one other busy process that made the cached
// loop 5x slower than one thread.) Between products the helper spins for kSpin, then sleeps.
using ChunkFn = void (*)(const void* ctx, int64_t r0, int64_t r1);

class RowPool {
 public:
  // Never destroyed, its helper detached: nothing to join at exit or in a forked child (where
  // the helper does not exist, and the caller, never waiting for unclaimed chunks, does all).
  static RowPool& instance() {
    static RowPool* pool = new RowPool;
    return *pool;
  }

  // Runs fn over rows [0, rows) in chunks of `chunk` rows (a multiple of 4 for the row kernels).
  void run(ChunkFn fn, const void* ctx, int64_t rows, int64_t chunk) {
    std::unique_lock<std::mutex> own(run_mutex_, std::try_to_lock);
    if (!own) {  // another thread's product holds the helper: this one runs alone
      fn(ctx, 0, rows);
      return;
    }
    start_helper();
    const uint64_t chunks = static_cast<uint64_t>((rows + chunk - 1) / chunk);
    job_ = {fn, ctx, rows, chunk};
    done_.store(0, std::memory_order_relaxed);
    ++gen_;
    state_.store(uint64_t(gen_) << 32 | chunks << 16);  // seq_cst: pairs with the helper's sleeping_ store
    if (sleeping_.load()) {
      std::lock_guard<std::mutex> g(sleep_mutex_);
      wake_.notify_one();
    }
    work();
    for (int spins = 0; done_.load(std::memory_order_acquire) < chunks; ++spins) {
      if (spins < 4096) _mm_pause();
      else std::this_thread::yield();  // the helper shares our core with someone: let it finish
    }
  }

 private:
  struct Job {
    ChunkFn fn = nullptr;
    const void* ctx = nullptr;
    int64_t rows = 0, chunk = 1;
  };
  static constexpr auto kSpin = std::chrono::microseconds(50);

  void start_helper() {
    if (started_) return;
    std::thread([this] { helper_loop(); }).detach();
    started_ = true;
  }

  // Claims and runs chunks until none is left. A helper's claim may land in a job newer than
  // the one it woke for (published after the old one's last chunk): a valid claim of that job.
  void work() {
    for (;;) {
      const uint64_t s = state_.fetch_add(1, std::memory_order_acq_rel);
      const uint64_t n = s & 0xffff, chunks = (s >> 16) & 0xffff;
      if (n >= chunks) return;
      // The job's fields are those of the claimed chunk's job: the publisher rewrites them only
      // after every chunk of the previous job is done, and this chunk is not.
      const Job j = job_;
      const int64_t r0 = static_cast<int64_t>(n) * j.chunk;
      j.fn(j.ctx, r0, std::min(j.rows, r0 + j.chunk));
      done_.fetch_add(1, std::memory_order_release);
    }
  }

  void helper_loop() {
    uint32_t seen = 0;
    for (;;) {
      auto t0 = std::chrono::steady_clock::now();
      for (int i = 0; uint32_t(state_.load(std::memory_order_acquire) >> 32) == seen; ++i) {
        _mm_pause();
        if ((i & 63) == 63 && std::chrono::steady_clock::now() - t0 > kSpin) {
          std::unique_lock<std::mutex> lk(sleep_mutex_);
          sleeping_.store(1);  // seq_cst: pairs with run()'s state_ store
          wake_.wait(lk, [&] { return uint32_t(state_.load() >> 32) != seen; });
          sleeping_.store(0);
          t0 = std::chrono::steady_clock::now();
        }
      }
      seen = uint32_t(state_.load(std::memory_order_acquire) >> 32);
      work();
    }
  }

  Job job_;
  uint32_t gen_ = 0;
  std::atomic<uint64_t> state_{0};  // generation (32 bits) | chunks (16) | next chunk to claim (16)
  std::atomic<uint64_t> done_{0};   // chunks of the current job finished
  std::atomic<int> sleeping_{0};
  bool started_ = false;  // under run_mutex_
  std::mutex run_mutex_, sleep_mutex_;
  std::condition_variable wake_;
};

// Splits rows over two threads when the product is large enough and two threads are allowed.
void for_rows(ChunkFn fn, const void* ctx, int64_t rows, int64_t cols) {
  if (rows < 64 || rows * cols < kGemvSplitWeights || codetalker::compute_threads() < 2) {
    fn(ctx, 0, rows);
    return;
  }
  // About 16 chunks of a multiple of 4 rows (the 4-row kernel), at least 16 rows each.
  const int64_t chunk = std::max<int64_t>(16, ((rows + 15) / 16 + 3) & ~int64_t(3));
  RowPool::instance().run(fn, ctx, rows, chunk);
}

template <typename T>
struct RowsJob {
  RowsFn<T> fn;
  const T* w;
  const float* scale;
  const float* x;
  float* y;
  int64_t cols;
};

template <typename T>
void gemv(RowsFn<T> kernel, const T* w, const float* scale, const float* x, const float* bias, float* y, int64_t rows,
          int64_t cols) {
  const RowsJob<T> job{kernel ? kernel : rows_scalar<T>, w, scale, x, y, cols};
  for_rows(
      [](const void* c, int64_t r0, int64_t r1) {
        const auto& j = *static_cast<const RowsJob<T>*>(c);
        j.fn(j.w, j.scale, j.x, j.y, r0, r1, j.cols);
      },
      &job, rows, cols);
  if (bias)
    for (int64_t r = 0; r < rows; ++r) y[r] += bias[r];
}

}  // namespace

bool gemv_kernels_available() { return kHalfRows != nullptr; }

void half_gemv(const uint16_t* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols) {
  gemv(kHalfRows, w, nullptr, x, bias, y, rows, cols);
}

void int8_gemv(const int8_t* w, const float* scale, const float* x, const float* bias, float* y, int64_t rows,
               int64_t cols) {
  gemv(kInt8Rows, w, scale, x, bias, y, rows, cols);
}

void float_gemv(const float* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols) {
  gemv(kFloatRows, w, nullptr, x, bias, y, rows, cols);
}

void weighted_row_sum(const float* v, const float* p, int64_t n, int64_t cols, float* out) {
  kWeightedSum(v, p, n, cols, out);
}

namespace {
struct AttendJob {
  const float *q, *k, *v, *bias;
  float* out;
  int64_t head_stride, n, hd;
};

// Heads [h0, h1) of attend_one_row.
void attend_heads(const void* ctx, int64_t h0, int64_t h1) {
  const auto& j = *static_cast<const AttendJob*>(ctx);
  const RowsFn<float> dot = kFloatRows ? kFloatRows : rows_scalar<float>;
  std::vector<float> s(static_cast<size_t>(j.n));
  for (int64_t h = h0; h < h1; ++h) {
    dot(j.k + h * j.head_stride, nullptr, j.q + h * j.hd, s.data(), 0, j.n, j.hd);
    float m = -std::numeric_limits<float>::infinity();
    for (int64_t r = 0; r < j.n; ++r) {
      if (j.bias) s[r] += j.bias[h * j.n + r];
      m = std::max(m, s[r]);
    }
    float z = 0;
    for (int64_t r = 0; r < j.n; ++r) z += (s[r] = std::exp(s[r] - m));
    for (int64_t r = 0; r < j.n; ++r) s[r] /= z;
    kWeightedSum(j.v + h * j.head_stride, s.data(), j.n, j.hd, j.out + h * j.hd);
  }
}
}  // namespace

void attend_one_row(const float* q, const float* k, const float* v, int64_t head_stride, const float* bias, float* out,
                    int64_t heads, int64_t n, int64_t hd) {
  const AttendJob job{q, k, v, bias, out, head_stride, n, hd};
  if (heads < 2 || heads * n * hd < kGemvSplitWeights || codetalker::compute_threads() < 2) {
    attend_heads(&job, 0, heads);
    return;
  }
  RowPool::instance().run(attend_heads, &job, heads, 1);
}

namespace {

// C (mr × 32) tile over k indices [0, kc): a broadcasts of A's rows times the panel's vectors,
// mr × 2 accumulators; starts from C (acc), the bias, or zero.
template <int MR>
__attribute__((target("avx512f"))) void packed_tile(const float* a, int64_t lda, const float* b, int64_t kc,
                                                    float* c, int64_t ldc, const float* bias, bool acc) {
  __m512 c0[MR], c1[MR];
#pragma GCC unroll 8
  for (int r = 0; r < MR; ++r) {
    if (acc) {
      c0[r] = _mm512_loadu_ps(c + r * ldc);
      c1[r] = _mm512_loadu_ps(c + r * ldc + 16);
    } else if (bias) {
      c0[r] = _mm512_loadu_ps(bias);
      c1[r] = _mm512_loadu_ps(bias + 16);
    } else {
      c0[r] = c1[r] = _mm512_setzero_ps();
    }
  }
  for (int64_t j = 0; j < kc; ++j) {
    const __m512 b0 = _mm512_loadu_ps(b + j * kPackedPanel), b1 = _mm512_loadu_ps(b + j * kPackedPanel + 16);
#pragma GCC unroll 8
    for (int r = 0; r < MR; ++r) {
      const __m512 ar = _mm512_set1_ps(a[r * lda + j]);
      c0[r] = _mm512_fmadd_ps(ar, b0, c0[r]);
      c1[r] = _mm512_fmadd_ps(ar, b1, c1[r]);
    }
  }
#pragma GCC unroll 8
  for (int r = 0; r < MR; ++r) {
    _mm512_storeu_ps(c + r * ldc, c0[r]);
    _mm512_storeu_ps(c + r * ldc + 16, c1[r]);
  }
}

using TileFn = void (*)(const float*, int64_t, const float*, int64_t, float*, int64_t, const float*, bool);
constexpr int kTileRows = 8;  // 16 accumulators + 2 panel vectors + 1 broadcast of 32 registers
constexpr TileFn kTiles[kTileRows] = {packed_tile<1>, packed_tile<2>, packed_tile<3>, packed_tile<4>,
                                      packed_tile<5>, packed_tile<6>, packed_tile<7>, packed_tile<8>};
// k per pass: 512 × 32 panel floats (64 KB) stay in L2 across all of A's row tiles; A's rows
// for one pass (m × 2 KB) too. Measured on this Zen 5 against 128, 256, 1024: about the best.
constexpr int64_t kPackedDepth = 512;

struct PackedJob {
  const float *a, *packed, *bias;
  float* c;
  int64_t lda, k, ldc, m;
};

// Panels [p0, p1) of a packed product.
void packed_panels(const void* ctx, int64_t p0, int64_t p1) {
  const auto& j = *static_cast<const PackedJob*>(ctx);
  for (int64_t k0 = 0; k0 < j.k; k0 += kPackedDepth) {
    const int64_t kc = std::min(kPackedDepth, j.k - k0);
    for (int64_t p = p0; p < p1; ++p) {
      const float* b = j.packed + (p * j.k + k0) * kPackedPanel;
      const float* bias = j.bias ? j.bias + p * kPackedPanel : nullptr;
      for (int64_t i = 0; i < j.m; i += kTileRows) {
        const int64_t mr = std::min<int64_t>(kTileRows, j.m - i);
        kTiles[mr - 1](j.a + i * j.lda + k0, j.lda, b, kc, j.c + i * j.ldc + p * kPackedPanel, j.ldc, bias, k0 > 0);
      }
    }
  }
}

}  // namespace

bool packed_gemm_available() { return __builtin_cpu_supports("avx512f"); }

void pack_weights(const float* w, int64_t n, int64_t k, float* packed) {
  for (int64_t p = 0; p < n / kPackedPanel; ++p)
    for (int64_t j = 0; j < k; ++j)
      for (int64_t c = 0; c < kPackedPanel; ++c)
        packed[(p * k + j) * kPackedPanel + c] = w[(p * kPackedPanel + c) * k + j];
}

void packed_gemm(const float* a, int64_t lda, const float* packed, int64_t n, int64_t k, const float* bias, float* c,
                 int64_t ldc, int64_t m) {
  const PackedJob job{a, packed, bias, c, lda, k, ldc, m};
  const int64_t panels = n / kPackedPanel;
  if (panels < 2 || m * n * k < (int64_t(1) << 20) || codetalker::compute_threads() < 2) {
    packed_panels(&job, 0, panels);
    return;
  }
  // Chunks of 2 panels: the two threads claim them as they go (a preempted helper claims fewer).
  RowPool::instance().run(packed_panels, &job, panels, 2);
}

namespace {
struct AttendRowsJob {
  const float *q, *k, *v;
  float* out;
  int64_t q_stride, k_stride, v_stride, out_stride, m, n, hd;
  float scale;
};

// Heads [h0, h1) of attend_rows: scores = Q·Kᵀ and out = P·V as packed products of K and Vᵀ
// packed per head (n·hd floats each: small against the products).
void attend_rows_heads(const void* ctx, int64_t h0, int64_t h1) {
  const auto& j = *static_cast<const AttendRowsJob*>(ctx);
  const int64_t np = (j.n + kPackedPanel - 1) / kPackedPanel * kPackedPanel;
  std::vector<float> kp(static_cast<size_t>(np * j.hd)), vp(static_cast<size_t>(j.n * j.hd)),
      s(static_cast<size_t>(j.m * np));
  for (int64_t h = h0; h < h1; ++h) {
    // K (n × hd) as a packed matrix of n columns (rows past n zero).
    for (int64_t p = 0; p < np / kPackedPanel; ++p)
      for (int64_t c = 0; c < kPackedPanel; ++c) {
        const int64_t r = p * kPackedPanel + c;
        const float* kr = j.k + r * j.k_stride + h * j.hd;
        for (int64_t d = 0; d < j.hd; ++d) kp[(p * j.hd + d) * kPackedPanel + c] = r < j.n ? kr[d] : 0.0f;
      }
    const PackedJob scores{j.q + h * j.hd, kp.data(), nullptr, s.data(), j.q_stride, j.hd, np, j.m};
    packed_panels(&scores, 0, np / kPackedPanel);
    for (int64_t i = 0; i < j.m; ++i) {  // softmax over the n real columns
      float* si = s.data() + i * np;
      float mx = -std::numeric_limits<float>::infinity();
      for (int64_t c = 0; c < j.n; ++c) mx = std::max(mx, si[c] *= j.scale);
      float z = 0;
      for (int64_t c = 0; c < j.n; ++c) z += (si[c] = std::exp(si[c] - mx));
      for (int64_t c = 0; c < j.n; ++c) si[c] /= z;
    }
    // Vᵀ (hd × n) packed: panel p holds V's columns 32p… row by row.
    for (int64_t p = 0; p < j.hd / kPackedPanel; ++p)
      for (int64_t r = 0; r < j.n; ++r)
        std::memcpy(&vp[(p * j.n + r) * kPackedPanel], j.v + r * j.v_stride + h * j.hd + p * kPackedPanel,
                    kPackedPanel * sizeof(float));
    const PackedJob mix{s.data(), vp.data(), nullptr, j.out + h * j.hd, np, j.n, j.out_stride, j.m};
    packed_panels(&mix, 0, j.hd / kPackedPanel);
  }
}
}  // namespace

void attend_rows(const float* q, int64_t q_stride, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                 float* out, int64_t out_stride, int64_t heads, int64_t m, int64_t n, int64_t hd, float scale) {
  const AttendRowsJob job{q, k, v, out, q_stride, k_stride, v_stride, out_stride, m, n, hd, scale};
  if (heads < 2 || m * n * hd < (int64_t(1) << 16) || codetalker::compute_threads() < 2) {
    attend_rows_heads(&job, 0, heads);
    return;
  }
  RowPool::instance().run(attend_rows_heads, &job, heads, 1);
}

void quantize_rows_int8(const float* w, int64_t rows, int64_t cols, int8_t* q, float* scale) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* wr = w + r * cols;
    float m = 0;
    for (int64_t c = 0; c < cols; ++c) m = std::max(m, std::fabs(wr[c]));
    const float s = m > 0 ? m / 127.0f : 1.0f;
    scale[r] = s;
    for (int64_t c = 0; c < cols; ++c)
      q[r * cols + c] = static_cast<int8_t>(std::clamp(std::lround(wr[c] / s), -127L, 127L));
  }
}

}  // namespace codetalker::infer
