// y = W·x (+ b) with W stored as IEEE half precision (float32 accumulation), for the
// cached engine mode's per-frame matrix-vector products: they stream every weight
// once per frame, so halving the bytes read is what speeds them up.
#pragma once

#include <cstdint>

namespace codetalker::infer {

// Whether this CPU has a vectorised kernel (AVX-512F, or AVX2 + FMA + F16C).
bool half_gemv_available();

// W: rows × cols halves, row-major; x: cols floats; y: rows floats; bias may be null.
// Two threads split the rows.
void half_gemv(const uint16_t* w, const float* x, const float* bias, float* y, int64_t rows, int64_t cols);

}  // namespace codetalker::infer
