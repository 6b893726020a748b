#include "half_gemv.h"

#include "codetalker/runtime.h"

#include <immintrin.h>

#include <cstring>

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

void rows_scalar(const uint16_t* w, const float* x, float* y, int64_t r0, int64_t r1, int64_t cols) {
  for (int64_t r = r0; r < r1; ++r) {
    float acc = 0;
    for (int64_t c = 0; c < cols; ++c) acc += half_to_float(w[r * cols + c]) * x[c];
    y[r] = acc;
  }
}

// 16 halves → floats (the maskz form: GCC 12 warns on the plain one's undefined source).
__attribute__((target("avx512f"))) inline __m512 load16(const uint16_t* p) {
  return _mm512_maskz_cvtph_ps(0xFFFF, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
}

__attribute__((target("avx512f"))) inline float sum16(__m512 v) {
  alignas(64) float t[16];
  _mm512_store_ps(t, v);
  float s = 0;
  for (float x : t) s += x;
  return s;
}

__attribute__((target("avx512f"))) void rows_avx512(const uint16_t* w, const float* x, float* y, int64_t r0,
                                                     int64_t r1, int64_t cols) {
  const int64_t body = cols & ~int64_t(15);
  int64_t r = r0;
  // Four rows at a time share each load of x.
  for (; r + 4 <= r1; r += 4) {
    const uint16_t* w0 = w + r * cols;
    __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
    for (int64_t c = 0; c < body; c += 16) {
      const __m512 xv = _mm512_loadu_ps(x + c);
      a0 = _mm512_fmadd_ps(load16(w0 + c), xv, a0);
      a1 = _mm512_fmadd_ps(load16(w0 + cols + c), xv, a1);
      a2 = _mm512_fmadd_ps(load16(w0 + 2 * cols + c), xv, a2);
      a3 = _mm512_fmadd_ps(load16(w0 + 3 * cols + c), xv, a3);
    }
    float s[4] = {sum16(a0), sum16(a1), sum16(a2), sum16(a3)};
    for (int64_t c = body; c < cols; ++c)
      for (int k = 0; k < 4; ++k) s[k] += half_to_float(w0[k * cols + c]) * x[c];
    std::memcpy(y + r, s, sizeof s);
  }
  for (; r < r1; ++r) {
    const uint16_t* wr = w + r * cols;
    __m512 a = _mm512_setzero_ps();
    for (int64_t c = 0; c < body; c += 16)
      a = _mm512_fmadd_ps(load16(wr + c),
                          _mm512_loadu_ps(x + c), a);
    float s = sum16(a);
    for (int64_t c = body; c < cols; ++c) s += half_to_float(wr[c]) * x[c];
    y[r] = s;
  }
}

__attribute__((target("avx2,fma,f16c"))) float sum8(__m256 v) {
  alignas(32) float t[8];
  _mm256_store_ps(t, v);
  return ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]));
}

__attribute__((target("avx2,fma,f16c"))) void rows_avx2(const uint16_t* w, const float* x, float* y, int64_t r0,
                                                         int64_t r1, int64_t cols) {
  const int64_t body = cols & ~int64_t(7);
  for (int64_t r = r0; r < r1; ++r) {
    const uint16_t* wr = w + r * cols;
    __m256 a0 = _mm256_setzero_ps(), a1 = a0;
    int64_t c = 0;
    for (; c + 16 <= body; c += 16) {
      a0 = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wr + c))),
                           _mm256_loadu_ps(x + c), a0);
      a1 = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wr + c + 8))),
                           _mm256_loadu_ps(x + c + 8), a1);
    }
    for (; c < body; c += 8)
      a0 = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wr + c))),
                           _mm256_loadu_ps(x + c), a0);
    float s = sum8(_mm256_add_ps(a0, a1));
    for (; c < cols; ++c) s += half_to_float(wr[c]) * x[c];
    y[r] = s;
  }
}

using RowsFn = void (*)(const uint16_t*, const float*, float*, int64_t, int64_t, int64_t);

RowsFn pick() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f")) return rows_avx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("f16c"))
    return rows_avx2;
  return nullptr;
}

const RowsFn kRows = pick();

}  // namespace

bool half_gemv_available() { return kRows != nullptr; }

void half_gemv(const uint16_t* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols) {
  const RowsFn fn = kRows ? kRows : rows_scalar;
  // Split at a multiple of 4 rows so both halves keep the 4-row kernel.
  const int64_t mid = rows < 64 ? rows : (rows / 2) & ~int64_t(3);
  // Two halves on two threads unless the process was asked for one (--threads 1) or the
  // product is too small to pay for waking a second thread (a 64-wide model's 64×64: its
  // threads then only spin against the BLAS pool's; measured: the bundled model streaming a
  // 13 s clip in real time took 49 s instead of 13.6 s).
  const bool split = mid < rows && rows * cols >= (int64_t(1) << 18) && codetalker::compute_threads() > 1;
#pragma omp parallel sections num_threads(2) if (split)
  {
#pragma omp section
    fn(w, x, y, 0, mid, cols);
#pragma omp section
    if (mid < rows) fn(w, x, y, mid, rows, cols);
  }
  if (bias)
    for (int64_t r = 0; r < rows; ++r) y[r] += bias[r];
}

}  // namespace codetalker::infer
