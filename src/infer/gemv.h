// y = W·x (+ b) for the cached engine mode's per-frame matrix-vector products, with W stored
// in half precision or as int8 with one float scale per row (float32 accumulation), and the
// one-row attention over cached keys/values the engine's loop runs per layer and frame. These
// products stream every weight once per frame (~200 MB a frame for full-size VOCASET), so the
// bytes read per weight are what sets their speed: half precision reads half the bytes of
// float32, int8 a quarter.
#pragma once

#include <cstdint>

namespace codetalker::infer {

// Whether this CPU has the vectorised kernels (AVX-512F, or AVX2 + FMA + F16C); without them
// a scalar loop runs.
bool gemv_kernels_available();

// W: rows × cols halves (IEEE binary16 bits), row-major; x: cols floats; y: rows floats;
// bias may be null.
void half_gemv(const uint16_t* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols);

// W: rows × cols int8, row-major, row r standing for scale[r] · w[r][·].
void int8_gemv(const int8_t* w, const float* scale, const float* x, const float* bias, float* y, int64_t rows,
               int64_t cols);
// W: rows × cols floats, row-major.
void float_gemv(const float* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols);

// out[0, cols) = Σ_j p[j] · v[j][·] over rows j in [0, n) of the row-major n × cols matrix v.
void weighted_row_sum(const float* v, const float* p, int64_t n, int64_t cols, float* out);

// Softmax attention of one query row per head over n cached rows (float32 throughout):
// out[h] = Σ_j softmax_j(q[h]·k[h][j] + bias[h][j]) · v[h][j], q already scaled. k and v hold
// head h's rows j at (h·head_stride + j·hd); q, out: heads × hd; bias: heads × n, or null.
// Split over heads between two threads when large enough.
void attend_one_row(const float* q, const float* k, const float* v, int64_t head_stride, const float* bias, float* out,
                    int64_t heads, int64_t n, int64_t hd);

// Row-wise symmetric quantisation of a float matrix for int8_gemv: scale[r] = max|w[r][·]| / 127
// (1 for an all-zero row), q = round(w / scale).
void quantize_rows_int8(const float* w, int64_t rows, int64_t cols, int8_t* q, float* scale);

// ---- float32 matrix products against pre-packed weights (the exact and window modes' stage-I
// re-decode over the prefix: m = 2…T rows, new every step). OpenBLAS packs the weights anew at
// every call and runs its AVX2 kernel; these read a copy packed once, with AVX-512F.
// Columns per panel of a packed matrix.
constexpr int64_t kPackedPanel = 32;
// Whether this CPU has the packed kernel (AVX-512F).
bool packed_gemm_available();
// W (n × k floats, row-major as a torch Linear stores it; n a multiple of kPackedPanel) →
// n/32 panels, each k rows of 32 columns: packed[(p·k + j)·32 + c] = W[32p + c][j].
void pack_weights(const float* w, int64_t n, int64_t k, float* packed);
// C (m × n, row stride ldc) = A (m × k, row stride lda) · Wᵀ (+ bias[n], may be null), W packed
// by pack_weights; `packed` may point at any panel (columns from there on). Float32
// accumulation in k order; split over the panels between two threads when large enough.
void packed_gemm(const float* a, int64_t lda, const float* packed, int64_t n, int64_t k, const float* bias, float* c,
                 int64_t ldc, int64_t m);

// Softmax attention of m query rows over n key/value rows per head, float32 (the exact
// re-decode's stage-I attention, without a BLAS call: OpenBLAS's pool, woken per product, spins
// on the cores the packed products run on): out[i] = Σ_j softmax_j(scale · q[i]·k[j]) v[j] per
// head. Head h's hd columns start at h·hd in the rows of q, k, v and out (row strides given);
// hd must be a multiple of kPackedPanel. Split over heads between two threads when large enough.
void attend_rows(const float* q, int64_t q_stride, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                 float* out, int64_t out_stride, int64_t heads, int64_t m, int64_t n, int64_t hd, float scale);

// Products of at least this many weights are split between two threads when the process
// may use two (codetalker::compute_threads()); smaller ones run on the calling thread.
constexpr int64_t kGemvSplitWeights = int64_t(1) << 18;

}  // namespace codetalker::infer
